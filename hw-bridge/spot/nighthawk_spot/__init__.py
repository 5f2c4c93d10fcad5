"""NightHawk's Spot pause/resume sidecar: Zenoh requests from the graph in, robot actions and acks out."""
