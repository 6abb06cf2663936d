"""The ``psomdp`` command, plan plots and most-likely paths."""
