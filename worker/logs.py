"""Structured logs of the API and the workers: one JSON object per line on stderr.

``MILLSTAB_LOG_FORMAT`` picks ``json`` (default) or ``text``; ``MILLSTAB_LOG_LEVEL`` the least
severe level. Every line has ``ts`` (UTC, ISO 8601), ``level``, ``logger`` and ``event`` (what
happened, a short fixed name such as ``request`` or ``chunk.finished``), then the fields of the
event (``job_id``, ``kind``, ``worker``, ``attempt``, ``duration_s``, ``outcome``, ...). A caught
exception adds ``exc_type``, ``exc`` and ``traceback``. The request id of the HTTP request being
served (``X-Request-ID``) is added to every line logged while serving it, and is stored with the
jobs it submits, so that the workers' lines about a job carry it too.

Usage::

    from worker.logs import get_logger, log_event
    log = get_logger(__name__)
    log_event(log, "chunk.finished", job_id=..., duration_s=1.2)
"""

from __future__ import annotations

import contextvars
import json
import logging
import sys
import traceback
from datetime import datetime, timezone
from typing import Any

#: request id of the HTTP request (or job) the current code serves
request_id_var: contextvars.ContextVar[str | None] = contextvars.ContextVar("millstab_request_id", default=None)

ROOT = "millstab"
_STANDARD = frozenset(logging.LogRecord("", 0, "", 0, "", (), None).__dict__) | {"message", "asctime", "event"}
_configured: tuple[str, str] | None = None


def get_logger(name: str) -> logging.Logger:
    """The logger ``millstab.<name>`` (under the one configured by :func:`configure`)."""
    return logging.getLogger(name if name.startswith(ROOT) else f"{ROOT}.{name}")


def _fields(record: logging.LogRecord) -> dict[str, Any]:
    out = {k: v for k, v in record.__dict__.items() if k not in _STANDARD and not k.startswith("_")}
    rid = request_id_var.get()
    if rid is not None:
        out.setdefault("request_id", rid)
    return out


class JsonFormatter(logging.Formatter):
    """One JSON object per record; values that JSON cannot hold are written as their ``str``."""

    def format(self, record: logging.LogRecord) -> str:
        line: dict[str, Any] = {
            "ts": datetime.fromtimestamp(record.created, tz=timezone.utc).isoformat(timespec="milliseconds")
            .replace("+00:00", "Z"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "event": getattr(record, "event", None) or record.getMessage(),
        }
        if getattr(record, "event", None) and record.args:
            line["message"] = record.getMessage()
        line.update(_fields(record))
        if record.exc_info and record.exc_info[0] is not None:
            etype, exc, tb = record.exc_info
            line["exc_type"] = etype.__name__
            line["exc"] = str(exc)
            line["traceback"] = "".join(traceback.format_exception(etype, exc, tb))
        return json.dumps(line, default=str, ensure_ascii=False)


class TextFormatter(logging.Formatter):
    """``<ts> <level> <logger> <event> key=value ...`` and the traceback below, for a terminal."""

    def format(self, record: logging.LogRecord) -> str:
        ts = datetime.fromtimestamp(record.created, tz=timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"
        event = getattr(record, "event", None) or record.getMessage()
        kv = " ".join(f"{k}={v}" for k, v in _fields(record).items())
        text = f"{ts} {record.levelname:<7} {record.name} {event} {kv}".rstrip()
        if record.exc_info and record.exc_info[0] is not None:
            text += "\n" + "".join(traceback.format_exception(*record.exc_info)).rstrip()
        return text


def configure(log_format: str = "json", level: str = "INFO", stream=None) -> None:
    """Send the ``millstab`` loggers to ``stream`` (stderr) in ``log_format``; idempotent (a second
    call with other values replaces the handler)."""
    global _configured
    root = logging.getLogger(ROOT)
    if _configured == (log_format, level) and root.handlers and stream is None:
        return
    handler = logging.StreamHandler(stream or sys.stderr)
    handler.setFormatter(JsonFormatter() if log_format == "json" else TextFormatter())
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level)
    root.propagate = False
    _configured = (log_format, level)


def configure_from(settings) -> None:
    """:func:`configure` with ``settings.log_format`` and ``settings.log_level``."""
    configure(settings.log_format, settings.log_level)


def log_event(logger: logging.Logger, event: str, level: int = logging.INFO, exc_info=None, **fields) -> None:
    """Log ``event`` with ``fields`` as structured data (``None`` values are left out)."""
    if logger.isEnabledFor(level):
        # a field named like a LogRecord attribute (``created``, ``name``, ...) gets a trailing "_"
        extra = {(f"{k}_" if k in _STANDARD else k): v for k, v in fields.items() if v is not None}
        extra["event"] = event
        logger.log(level, event, extra=extra, exc_info=exc_info)
