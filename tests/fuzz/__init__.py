"""Fuzz tests: every input ends in a documented exit code with a one-line message.

A bounded sample runs with the default suite; ``pytest -m fuzz tests/fuzz`` runs the long
campaign (>= 10^4 inputs) and prints the inputs per surface and outcome at the end.
"""
