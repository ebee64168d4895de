"""One module per ``dse`` verb, each with ``add_command`` (its parser) and ``run`` (what it does)."""
