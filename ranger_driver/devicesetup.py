"""The device side of a run: the adapter factory, the port's bit rate, a fake for a URL.

The CLI is the one layer that knows the fakes: a ``fake://KIND?key=value``
URL starts a built-in fake on a pty (``fakes.serve``), and the run opens
that pty like any other port.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ranger_driver.config import ConfigError, RunConfig
from ranger_driver.devices import registry
from ranger_driver.fakes import serve


def make_adapter_factory(config: RunConfig, *, passive: bool = False) -> Callable[..., Any]:
    """A function that builds a fresh adapter (see ``registry.adapter_factory``); the
    settings are built now, so bad ones raise ConfigError now."""
    name = config.get("device.adapter")
    try:
        return registry.adapter_factory(name, config.adapter_settings(), passive=passive)
    except (KeyError, ValueError) as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise ConfigError(f"{name}: {message}") from None
    except Exception as exc:  # adapters' own validation errors (FrameSpecError...)
        if type(exc).__name__.endswith("Error") and not isinstance(exc, RuntimeError):
            raise ConfigError(f"{name}: {exc}") from None
        raise


def default_baud(config: RunConfig) -> int:
    """The configured bit rate, else the adapter family's default."""
    return config.get("device.baud") or config.family().baud(config.adapter_settings())


def start_url_fake(url: str) -> Any:
    """Start the fake a ``fake://KIND?key=value&...`` URL names; ``.path`` is what to open."""
    try:
        return serve.start_url(url)
    except (ValueError, KeyError, SystemExit) as exc:
        message = exc.args[0] if exc.args else str(exc)
        raise ConfigError(f"{url}: {message}") from None
    except OSError as exc:  # no pty to be had
        raise ConfigError(f"{url}: cannot start the fake: {exc.strerror or exc}") from None
