"""Stability atlas along a tool path (``millstab.atlas/1``): the lobes of every station of a tool
path, for the part as it is at that station and the machine at that station's axis positions."""

# the wire models here build on solver.spec, whose simulation request takes a tool path from
# them: importing solver.spec first (whichever module is asked for) keeps that cycle in order
from .. import spec as _spec  # noqa: E402,F401
