"""dse service: the HTTP API around :mod:`dse_engine`.

Designs are queued in the database and solved by worker processes owned by the
server process, so that a long SDP never blocks a request. Layout:

- ``status.py`` a design's status and its state machine (stdlib only: the CLI reads it too)
- ``api/``      one router per resource (``routes/``), assembled in ``api/main.py``; dependencies
- ``schemas/``  the request and response models, one module per resource
- ``db/``       SQLAlchemy tables, the engine/session setup, Alembic upgrade
- ``store/``    the only code that reads and writes the tables: ``DesignStore``, ``StudyStore`` and
                ``WebhookStore`` on one base, each method its own transaction, returning frozen records
- ``studies.py`` a study request's designs and its ranked document, from the store's records
- ``links.py``  the paths of every resource, for the answers and the webhook messages alike
- ``jobs/``     the backends that run designs: the worker pool, the Dask cluster, the worker itself
"""
