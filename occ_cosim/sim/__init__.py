"""The simulation: the steppable episode (the loop, the last line of defence, the recorder), its metrics, and
the Gymnasium environment on top of it."""
