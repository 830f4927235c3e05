"""The world: sites (network, path frame, map, goal), the network builder, scenarios and their families,
the actors' footprints, the libsumo bridge and the scripted world."""
