"""The ``millstab`` command line (see ``docs/spec/cli.md``)."""
