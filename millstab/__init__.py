"""millstab: milling stability prediction, simulation and identification."""

__version__ = "0.1.0"
