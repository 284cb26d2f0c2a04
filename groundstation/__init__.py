"""Optical-flow terrain-following ground station (Herisse, Russotto, Hamel, Mahony, ICRA 2009)."""

__version__ = "0.1.0"
