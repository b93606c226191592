"""Helpers the tests import (``from helpers import ...``); fixtures are in ``conftest.py``.

- CLI subprocesses (``cli``): ``CLI``, ``run_cli``, ``run_ok``, ``log_from``,
  ``check_valid``, ``start_cli`` (background) and ``stop_process``.
- Fake devices as subprocesses (``fake_processes``): ``FakeProcesses.start(kind,
  *args, truth=False)`` -> ``FakeProcess`` (``path``, ``stop_cleanly()`` -> the
  fake's counters, ``rows()`` of its truth file, ``kill()``); the ``fakes``
  fixture is a ``FakeProcesses`` that stops them all after the test.
- ``wait_for(condition, timeout, what)``: poll with a deadline.
- ``unplug_while_logging`` (``unplug``): unplug an in-process fake under a running ``log``.
- ``IdleAdapter`` (``adapters``): a device adapter that does nothing, for base-class tests.
- ``with_peak_memory(call)`` (``memory``): a call's result and its peak traced memory.
- ``feed_passive(adapter, chunks)`` (``passive``): a recording through a passive adapter.
- ``fed_in_pieces(feed, data, cuts)`` (``pieces``): a decoder fed its input cut into pieces.
- Logs (``logs``): ``read_records`` and the per-type filters, ``logged``,
  ``count_scans``, ``log_bytes``, ``as_logged``, ``record_key``, ``run_summary``.
- ``match_scene`` (``scene``): logged Hokuyo scans against the fake's truth rows;
  ``fit_turns``: a client's turns from a spinning-lidar fake against its scene.
- ``real_data(name)`` (``real_data``): a real recording, or skip.
- SCIP messages checked independently of the decoder: ``helpers.scip_messages``.
- ``client_bug(client, reason, raises)`` (``client_bugs``): a third-party client's bug as a
  strict xfail (tests/clients).
"""

from .adapters import IdleAdapter
from .cli import (
    CLI,
    RUN_TIMEOUT,
    check_valid,
    cli_env,
    log_from,
    run_cli,
    run_ok,
    start_cli,
    stop_process,
)
from .client_bugs import client_bug
from .fake_processes import START_TIMEOUT, STOP_TIMEOUT, FakeProcess, FakeProcesses
from .logs import (
    RANGES_LINE,
    as_logged,
    config_records,
    count_scans,
    geometry_records,
    intensities_records,
    log_bytes,
    logged,
    ranges_records,
    read_records,
    record_key,
    run_summary,
    stamped_intensities,
    stamped_ranges,
)
from .memory import with_peak_memory
from .passive import feed_passive
from .pieces import fed_in_pieces
from .real_data import REAL_DATA_ENV, real_data, real_data_dir
from .scene import fit_turns, match_scene
from .unplug import unplug_while_logging
from .waiting import wait_for

__all__ = [
    "CLI",
    "RANGES_LINE",
    "REAL_DATA_ENV",
    "RUN_TIMEOUT",
    "START_TIMEOUT",
    "STOP_TIMEOUT",
    "FakeProcess",
    "FakeProcesses",
    "IdleAdapter",
    "as_logged",
    "check_valid",
    "client_bug",
    "cli_env",
    "config_records",
    "feed_passive",
    "fed_in_pieces",
    "count_scans",
    "geometry_records",
    "intensities_records",
    "log_from",
    "log_bytes",
    "logged",
    "fit_turns",
    "match_scene",
    "ranges_records",
    "read_records",
    "real_data",
    "real_data_dir",
    "record_key",
    "run_cli",
    "run_ok",
    "run_summary",
    "stamped_intensities",
    "stamped_ranges",
    "start_cli",
    "stop_process",
    "unplug_while_logging",
    "wait_for",
    "with_peak_memory",
]
