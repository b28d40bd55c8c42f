"""Pure-numpy asset builders (no bpy): the Cessna 172 intruder and the DEM terrain."""
