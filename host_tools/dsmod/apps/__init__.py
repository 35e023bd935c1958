"""Applications built on the core and the loop: the figures and the experiments."""
