"""Sweeps (placeholder while the campaign engine lands)."""


def parse_sets(values):
    raise NotImplementedError


def run_sweep(*a, **k):
    raise NotImplementedError
