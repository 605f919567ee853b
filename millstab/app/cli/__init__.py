"""The ``millstab`` command line (see ``../shared/spec/cli.md``)."""
