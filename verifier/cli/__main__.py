"""``python -m twinguard.verifier.cli`` (or ``python -m twinguard``): the twinguard command."""

from . import main

main()
