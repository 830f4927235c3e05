"""Figures: run overviews, the grid picture, animations and their frames, batch figures, the sumo-gui replay."""
