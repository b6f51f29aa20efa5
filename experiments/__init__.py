"""Reproducing the paper's experiments; `experiments.score` defines the normalized score."""
