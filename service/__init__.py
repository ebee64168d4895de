"""dse service: the HTTP API around :mod:`dse_engine`.

Designs are queued in the database and solved by worker processes owned by the
server process, so that a long SDP never blocks a request. Layout:

- ``api/``     routers (one per resource), dependencies, the assembled router
- ``db/``      SQLAlchemy tables, the engine/session setup, Alembic upgrade
- ``store/``   queries and writes used by the routes (designs, gains, history)
- ``jobs/``    the queue's state transitions, the worker process, the pool
"""
