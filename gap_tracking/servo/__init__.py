"""The servo stage: a simulated lateral axis of the welding head."""
