"""The drone: range filtering, localisation, strategies and the vehicle (pure cores).

``drone.core.DroneCore`` turns RSSI samples and the drone's own pose into vehicle
commands; ``drone/node.py`` wires it to Zenoh. Nothing here reads files, clocks or the
network, and nothing here ever sees a target's true position.
"""
