"""The SUMO networks' plain-XML sources, their netconvert builds and SUMO configurations, shipped as package data
so that an installed wheel finds them (``occ_cosim.world.network`` locates them through this package)."""
