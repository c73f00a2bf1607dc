"""The measurement stage: where the gap lies in one frame."""

# What the filter can be fed: the production measurement (robust.py, as the nodes run it)
# or the paper's method (reference.py), to compare filters at the paper's input noise.
MEASUREMENTS = ("robust", "reference")
