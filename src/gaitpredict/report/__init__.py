"""Results people can look at: plots, video, OpenSim export, HTML report."""
