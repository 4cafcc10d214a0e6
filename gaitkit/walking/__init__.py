"""Walking prediction: the one-step problem, its solution and its outputs."""
