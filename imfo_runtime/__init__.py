"""IMFO Workbench: speed-adaptive learning from demonstration for the Kinova JACO."""
__version__ = "0.1.0"
