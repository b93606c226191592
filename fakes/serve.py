"""One way to start a fake device: by kind and options, for the ``fake`` command, ``fake://``
URLs and tests.

A kind is an adapter family with a fake (``devices.registry``); its module
(``Family.fake``) defines ``add_fake_arguments(parser)`` and
``make_device(args)``, and may define ``QUERY_ALIASES`` (short names for
options in URLs). ``fake://KIND?key=value&...`` names a kind and its
options (the command's flags with dashes as underscores) plus the host keys
``link`` (a symlink kept pointing at the pty) and ``tcp`` (serve on
127.0.0.1:PORT instead, 0 = any); ``start_url`` serves it in this process.
"""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Mapping
from types import ModuleType
from typing import Any
from urllib.parse import parse_qsl, urlsplit

from ranger_driver.devices import registry

SCHEME = "fake://"
_TRUE = ("1", "true", "yes", "on", "")


def kinds() -> list[str]:
    """The families that have a fake."""
    return [name for name, fam in registry.FAMILIES.items() if fam.fake]


def fake_module(kind: str) -> ModuleType:
    """The module of ``kind``'s fake; KeyError names the known kinds."""
    fam = registry.FAMILIES.get(kind)
    if fam is None or fam.fake is None:
        raise KeyError(f"unknown fake {kind!r} ({', '.join(kinds())})")
    return importlib.import_module(fam.fake)


def parse_url(url: str) -> tuple[str, dict[str, str]]:
    """``fake://KIND?k=v&...`` -> (KIND, {k: v}); the last value of a repeated key wins."""
    parts = urlsplit(url)
    kind = parts.netloc or parts.path.strip("/")
    return kind, dict(parse_qsl(parts.query, keep_blank_values=True))


def url_settings(url: str) -> dict[str, str]:
    """What a ``fake://`` URL implies for the run, as config keys: the adapter, and the
    family's ``url_keys`` among the fake's options (``fake://sick?variant=100,1``)."""
    kind, query = parse_url(url)
    fam = registry.FAMILIES.get(kind)
    if fam is None:
        return {}
    implied = {"device.adapter": kind}
    for key in fam.url_keys:
        name = key.split(".", 1)[1]
        if name in query:
            implied[key] = query[name]
    return implied


class _OptionParser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        raise ValueError(f"{self.prog}: {message}")


def _value(raw: Any) -> str:
    return str(raw[-1] if isinstance(raw, list | tuple) else raw)


def make_device(kind: str, options: Mapping[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The fake device for ``options`` (values: strings or lists of strings) and the host
    options among them (``link``, ``tcp``, ``auto_link``). ValueError names a bad key."""
    module = fake_module(kind)
    parser = _OptionParser(prog=f"{SCHEME}{kind}", add_help=False)
    module.add_fake_arguments(parser)
    aliases: Mapping[str, str] = getattr(module, "QUERY_ALIASES", {})
    actions = {a.dest: a for a in parser._actions}
    argv: list[str] = []
    host: dict[str, Any] = {"link": None, "tcp": None}
    for raw_key, raw_value in options.items():
        key = aliases.get(raw_key, raw_key.replace("-", "_"))
        value = _value(raw_value)
        if key == "link":
            host["link"] = value
        elif key == "tcp":
            try:
                host["tcp"] = int(value)
            except ValueError:
                raise ValueError(f"{parser.prog}: tcp={value!r}: expected a port number") from None
        elif key not in actions:
            raise ValueError(f"{parser.prog}: unknown query key {raw_key!r}")
        elif actions[key].nargs == 0:  # a flag
            if value.strip().lower() in _TRUE:
                argv.append(actions[key].option_strings[0])
        else:
            argv += [actions[key].option_strings[0], value]
    args = parser.parse_args(argv)
    # with disconnect faults the pty comes back under a new name: give clients a fixed one
    host["auto_link"] = getattr(args, "disconnect_every", None) is not None
    return module.make_device(args), host


def host_for(
    device: Any, *, link: str | None = None, tcp: int | None = None, auto_link: bool = False
):
    """The host that serves ``device`` on a pty (or on 127.0.0.1:``tcp``), not started yet
    (``.start()``, then ``.path`` for clients, ``.stop()``)."""
    from ranger_driver.fakes.pty import PtyHost, TcpHost

    if tcp is not None:
        return TcpHost(device, tcp)
    return PtyHost(device, link, auto_link=auto_link)


def serve(device: Any, **host: Any):
    """Serve ``device`` (host options as ``host_for``); returns the started host."""
    return host_for(device, **host).start()


def start(kind: str, options: Mapping[str, Any]):
    """Start ``kind``'s fake with ``options`` in this process (see ``make_device``)."""
    device, host = make_device(kind, options)
    return serve(device, **host)


def start_url(url: str):
    """Start the fake a ``fake://KIND?key=value&...`` URL names."""
    kind, query = parse_url(url)
    return start(kind, query)
