"""The HTTP layer: one router per resource, assembled in :mod:`service.api.main`."""
