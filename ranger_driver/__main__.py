"""``python -m ranger_driver`` runs the same CLI as the ``ranger-driver`` script."""

from ranger_driver.cli import main

raise SystemExit(main())
