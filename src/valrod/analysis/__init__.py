"""Analysis of a state of any rod problem: its stability (``rod_stability``)."""
