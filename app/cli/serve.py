"""``millstab serve``, ``millstab worker`` and ``millstab keys create|list|revoke``."""

from __future__ import annotations

import os
import signal
import threading
from contextlib import contextmanager
from datetime import datetime, timezone
from typing import Optional

import typer

keys_cli = typer.Typer(help="Manage the API keys of the web service (stored hashed in MILLSTAB_DATA_DIR).",
                       no_args_is_help=True)


def serve_command(
    host: str = typer.Option("127.0.0.1", "--host", help="Address to bind."),
    port: int = typer.Option(8000, "--port", help="Port to bind."),
) -> None:
    """Run the web service: API + dashboard (+ local workers in the embedded mode).

    Embedded when MILLSTAB_BROKER_URL is unset (no external service, job store under
    MILLSTAB_DATA_DIR); distributed when it is set (jobs go to `millstab worker` processes).
    """
    import uvicorn

    from ..api import create_app
    from ..api.settings import ApiSettings

    settings = ApiSettings()
    from worker.process import StartupError, check_folders
    from .common import fail

    try:
        check_folders(settings.data_dir)
    except StartupError as exc:
        fail(str(exc))
    app = create_app(settings, embedded_workers="processes" if settings.embedded else None)
    shown = "127.0.0.1" if host in ("0.0.0.0", "::") else host
    mode = "embedded" if settings.embedded else f"distributed (broker {settings.broker_url})"
    typer.echo(f"millstab {mode}, data in {settings.data_dir.resolve()}", err=True)
    typer.echo(f"dashboard: http://{shown}:{port}/", err=True)
    config = uvicorn.Config(app, host=host, port=port, log_level=os.environ.get("MILLSTAB_LOG_LEVEL", "warning").lower(),
                            access_log=False,  # the application logs one structured line per request
                            # X-Forwarded-For names the client only when it comes from a trusted proxy
                            proxy_headers=bool(settings.trusted_proxy_list),
                            forwarded_allow_ips=",".join(settings.trusted_proxy_list) or None,
                            timeout_graceful_shutdown=3)
    _prompt_server_class()(config, app).run()


def _prompt_server_class():
    import uvicorn
    from uvicorn.server import HANDLED_SIGNALS

    class PromptServer(uvicorn.Server):
        """uvicorn's server, with a prompt shutdown on SIGTERM/SIGINT.

        At the signal (not only after the open connections have drained) the event streams are
        told to end and the local workers to stop, so that the shutdown takes about a second, not
        the graceful timeout plus the workers' join timeout. After a clean shutdown the process
        exits 0 instead of re-raising the signal (which would skip the interpreter's clean-up).
        """

        def __init__(self, config, app):
            super().__init__(config)
            self.millstab_app = app

        def handle_exit(self, sig, frame) -> None:
            super().handle_exit(sig, frame)
            state = self.millstab_app.state
            state.stopping.set()
            workers = getattr(state, "workers", None)
            if workers is not None:
                workers.begin_stop()

        @contextmanager
        def capture_signals(self):
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            original = {sig: signal.signal(sig, self.handle_exit) for sig in HANDLED_SIGNALS}
            try:
                yield
            finally:
                for sig, handler in original.items():
                    signal.signal(sig, handler)

    return PromptServer


def worker_command(
    concurrency: int = typer.Option(1, "--concurrency", "-c", help="Worker processes (one job each)."),
    name: Optional[str] = typer.Option(None, "--name", "-n", help="Celery node name (default millstab@<host>)."),
    loglevel: str = typer.Option("warning", "--loglevel", help="Celery log level."),
) -> None:
    """Run a Celery worker of the distributed mode (broker from MILLSTAB_BROKER_URL)."""
    from worker.config import Settings
    from .common import fail

    if not Settings().broker_url:
        fail("MILLSTAB_BROKER_URL is not set: `millstab worker` is for the distributed mode "
             "(the embedded `millstab serve` runs its own workers)")
    from worker.process import StartupError, check_folders

    try:
        check_folders(None)  # a worker of the distributed mode keeps no data of its own
    except StartupError as exc:
        fail(str(exc))
    from worker.tasks import app

    argv = ["worker", "--pool", "prefork", f"--concurrency={concurrency}", "-Q", "millstab",
            f"--loglevel={loglevel}", "--without-gossip", "--without-mingle"]
    if name:
        argv += ["-n", name]
    app.worker_main(argv)


def _store():
    from worker.config import Settings
    from worker.store import open_store

    return open_store(Settings())


def _when(t: float | None) -> str:
    return "-" if t is None else datetime.fromtimestamp(t, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%SZ")


@keys_cli.command("create")
def keys_create(name: str = typer.Option(..., "--name", help="Who or what the key is for.")) -> None:
    """Create an API key and print it (it is shown this once; only its hash is stored)."""
    key, secret = _store().create_key(name)
    typer.echo(secret)
    typer.echo(f"created key {key.id} ({name}); send it as the X-API-Key header", err=True)


@keys_cli.command("list")
def keys_list() -> None:
    """List the API keys (id, name, created, revoked)."""
    for k in _store().list_keys():
        typer.echo(f"{k.id}\t{k.name}\t{_when(k.created_at)}\t{'revoked ' + _when(k.revoked_at) if k.revoked_at else 'active'}")


@keys_cli.command("revoke")
def keys_revoke(key_id: str = typer.Argument(..., help="The key id shown by `millstab keys list`.")) -> None:
    """Revoke an API key: its requests are refused from now on (its jobs stay)."""
    from .common import fail

    if not _store().revoke_key(key_id):
        fail(f"no active key {key_id}")
    typer.echo(f"revoked {key_id}", err=True)


def register(cli: typer.Typer) -> None:
    cli.command("serve")(serve_command)
    cli.command("worker")(worker_command)
    cli.add_typer(keys_cli, name="keys")
