"""The ``dse`` command line: the engine's commands (analyze, design, simulate, plot, export, example)
and the service's (serve, db, and the client commands submit, status, gains, cancel, designs, history).

The engine (:mod:`dse_engine`) stays a library; this package is its one command-line shell.
"""
