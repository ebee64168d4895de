"""The design problem: plant, sensors, graph, noise, options, gains and the problem document."""
