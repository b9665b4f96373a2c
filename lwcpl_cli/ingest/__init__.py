"""Logs to demonstrations (`lwcpl ingest`): read, clean, resample, smooth, differentiate, crop,
fit circles. :func:`ingest_logs` is the entry point; :class:`IngestOptions` its settings.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from lwcpl_cli._lazy import lazy_exports

_EXPORTS = {
    "ingest_logs": ".log_ingest", "ingest_log": ".log_ingest", "IngestOptions": ".log_ingest",
    "IngestReport": ".report", "DemoReport": ".report",
    "fit_circle": ".circle",
    "NotCircular": ".errors", "NoContact": ".errors", "RobotAtRest": ".errors", "TooSparse": ".errors",
}

__all__ = list(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from lwcpl_cli.ingest.circle import fit_circle
    from lwcpl_cli.ingest.errors import NoContact, NotCircular, RobotAtRest, TooSparse
    from lwcpl_cli.ingest.log_ingest import IngestOptions, ingest_log, ingest_logs
    from lwcpl_cli.ingest.report import DemoReport, IngestReport
