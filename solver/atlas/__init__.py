"""Stability atlas along a tool path (``millstab.atlas/1``): the lobes of every station of a tool
path, for the part as it is at that station and the machine at that station's axis positions."""
