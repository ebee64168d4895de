"""Studies: one design per single change of a problem (an edge or a sensor), ranked."""
