"""twinguard.models: the bundled PRISM templates (``*.prism.j2``) and scenarios (``*.toml``); data only."""
