"""Numbers (metrics), figures (plots) and the Markdown report of simulations and solves."""
