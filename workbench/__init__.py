"""SfM Workbench: train, record and inspect SfMLearner++ and its SfMLearner baseline."""

__version__ = "0.1.0"
