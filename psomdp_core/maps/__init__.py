"""
Grid worlds.

Map files, occupancy images, cell geometry and maps that change at run time.
"""
