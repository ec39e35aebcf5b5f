"""Fuzz tests (issue 13): every input ends in a documented exit code with a one-line message, and
every answer agrees with an independent check.

Surfaces: scenario files (test_scenarios), PRISM files and properties (test_prism, with the
Storm-free reference of mdp_program/mdp_reference), observation streams (test_streams), mission
logs (test_logs), kill -9 and resume of monitor and campaign (test_kill_resume), two writers on
one run folder (test_concurrent_writers). The rules are in
harness.problems; defects found and not fixed yet are strict xfails in test_regressions, named in
known.py.

- ``pytest tests/fuzz`` (part of the default suite): a bounded, derandomised sample of each fuzzer.
- ``pytest -m fuzz tests/fuzz``: the campaigns, >= 10^4 inputs; the counts per surface, exit code and
  kind of outcome are printed at the end. TWINGUARD_FUZZ_SCALE (default 1) scales every campaign,
  TWINGUARD_FUZZ_SEED (default 0) picks another reproducible set of inputs, and reproducers of
  findings go to TWINGUARD_FUZZ_FINDINGS (default $TMPDIR/twinguard-fuzz-findings).
"""
