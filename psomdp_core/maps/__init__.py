"""
Grid worlds: the navigation PSO-MDPs and the maps they are built from.

The package holds map files, occupancy images, cell geometry and maps that change at run time.
"""
