"""``millstab``: the command line. Each group of commands lives in a module of its own."""

from __future__ import annotations

import os

# One BLAS thread per process: on small matrices threaded BLAS is many times slower.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import typer  # noqa: E402

from . import atlas  # noqa: E402
from . import check  # noqa: E402
from . import diagnose  # noqa: E402
from . import identify  # noqa: E402
from . import lobes  # noqa: E402
from . import serve  # noqa: E402
from . import simulate  # noqa: E402

cli = typer.Typer(
    name="millstab",
    help="Milling stability: lobe diagrams, simulation, identification and the web service.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # plain click help: the rich panels list --help with a "<bool>" type column
    rich_markup_mode=None,
)


@cli.callback()
def _root() -> None:
    """Milling stability: lobe diagrams, simulation, identification and the web service."""


lobes.register(cli)
identify.register(cli)
diagnose.register(cli)
serve.register(cli)
simulate.register(cli)
atlas.register(cli)
check.register(cli)


def main() -> None:
    """Console entry point."""
    cli()


if __name__ == "__main__":
    main()
