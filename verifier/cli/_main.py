"""The ``twinguard`` command group; the commands register themselves from their modules."""

import click


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="twinguard")
def main():
    """twinguard: risk-aware, formally verified mission planning for digital twins."""
