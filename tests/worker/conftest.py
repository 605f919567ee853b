"""The worker tests' job store: both stores, from :mod:`_store_kit`."""

from _store_kit import store  # noqa: F401  (the fixture)
