"""amb-codesign: co-design of the digital AMB controller for a CMG rotor with an elastic
disk-axis (ENV) mode. See README.md for the tour."""

__version__ = "0.1.0"
