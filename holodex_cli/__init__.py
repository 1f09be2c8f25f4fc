"""holodex: raw dexterous-hand demonstrations to visual nearest-neighbour policies."""

__version__ = "0.6.0"
