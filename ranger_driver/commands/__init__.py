"""One module per CLI subcommand; ``ranger_driver.cli`` parses and dispatches."""
