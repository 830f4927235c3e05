"""Perception: the occlusion grid, its counts and the detection of persons."""
