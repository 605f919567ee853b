"""What every CLI command shares: reading and validating JSON, writing results, exit codes,
a progress bar on stderr."""

from __future__ import annotations

import json
import sys
import threading
import time
from pathlib import Path
from typing import TypeVar

import typer
from pydantic import BaseModel, ValidationError

from solver.errors import InvalidInputError

from ..validation import field_errors, format_errors

M = TypeVar("M", bound=BaseModel)

EXIT_INVALID = 2
EXIT_FAILURE = 1


def format_validation_error(err: ValidationError) -> str:
    """One line per invalid field: ``path: message (got value)``."""
    return format_errors(field_errors(err.errors()))


def fail(message: str, code: int = EXIT_INVALID) -> None:
    """Print ``message`` on stderr and exit with ``code``."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def load_request(path: Path, model: type[M]) -> M:
    """Read ``path`` as JSON and validate it as ``model``; exit 2 with a clear message if invalid."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        fail(f"{path}: cannot read ({exc.strerror or exc})")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        fail(f"{path}: not valid JSON (line {exc.lineno}, column {exc.colno}: {exc.msg})")
    try:
        return model.model_validate(data)
    except ValidationError as exc:
        fail(f"{path} is not a valid {model.__name__}:\n{format_validation_error(exc)}")


def write_json(data: BaseModel | dict, out: Path | None) -> None:
    """Write ``data`` as JSON to ``out`` (atomically) or to stdout."""
    if isinstance(data, BaseModel):
        text = data.model_dump_json(indent=1)
    else:
        text = json.dumps(data, indent=1)
    if out is None:
        sys.stdout.write(text + "\n")
        return
    write_text_atomic(Path(out), text + "\n")


def emit(kind: str, result: BaseModel | dict, out: Path | None) -> dict:
    """Write a result (``write_json``) and, when it goes to a file, one summary line on stderr;
    returns the result as plain data."""
    from .summary import SUMMARIES

    data = json.loads(result.model_dump_json()) if isinstance(result, BaseModel) else result
    write_json(data, out)
    if out is not None:
        typer.echo(f"{SUMMARIES[kind](data)} -> {out}", err=True)
    return data


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename: never half-written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(path)


class ProgressBar:
    """A progress callback that draws a bar on stderr once the work has lasted ``delay_s``.

    The bar is redrawn with the elapsed time every ``redraw_s`` from a background thread too, so
    that a long step between two progress reports (reading a campaign, fitting a model) still
    shows that the work goes on.
    """

    def __init__(self, label: str, delay_s: float = 1.0, width: int = 30, redraw_s: float = 0.5):
        self.label = label
        self.delay_s = delay_s
        self.width = width
        self.start = time.perf_counter()
        self.shown = False
        self.enabled = True
        self.fraction = 0.0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._redraw, args=(redraw_s,), name="progress", daemon=True)
        self._thread.start()

    def _redraw(self, period: float) -> None:
        while not self._stop.wait(period):
            self._draw()

    def _draw(self) -> None:
        elapsed = time.perf_counter() - self.start
        if not self.enabled or elapsed < self.delay_s:
            return
        with self._lock:
            if self._stop.is_set():
                return
            filled = int(round(self.width * self.fraction))
            sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (self.width - filled)}] "
                             f"{self.fraction:4.0%}  {elapsed:.0f} s")
            sys.stderr.flush()
            self.shown = True

    def __call__(self, fraction: float) -> None:
        self.fraction = min(max(float(fraction), 0.0), 1.0)
        self._draw()

    def close(self) -> None:
        with self._lock:
            if self._stop.is_set():
                return
            self._stop.set()
            if self.shown:
                sys.stderr.write("\n")
                sys.stderr.flush()


def run_solver(func, *args, label: str = "working"):
    """Call a solver function with a progress bar; map solver errors to exit codes."""
    bar = ProgressBar(label)
    try:
        return func(*args, progress=bar)
    except InvalidInputError as exc:
        bar.close()
        fail(str(exc), EXIT_INVALID)
    except ValidationError as exc:
        bar.close()
        fail(format_validation_error(exc), EXIT_INVALID)
    finally:
        bar.close()
