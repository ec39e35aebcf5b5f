"""``python -m twinguard``: the twinguard command."""

from twinguard.verifier.cli import main

main()
