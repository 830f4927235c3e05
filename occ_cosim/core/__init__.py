"""The base of the house: validated parameters and the ego's body, frames and oriented boxes, the compiled
kernels, files written complete or not at all. Imports nothing of the project."""
