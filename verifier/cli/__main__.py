"""``python -m verifier.cli``: the twinguard command."""

from . import main

main()
