"""The measurement stage: where the gap lies in one frame."""
