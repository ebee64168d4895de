"""Request and response models of the API, one module per resource (the tables are in :mod:`service.db.models`)."""
