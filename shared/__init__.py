"""Code shared by the beacon, drone and ground-station programs.

A leaf package: it imports none of the three programs.
"""
