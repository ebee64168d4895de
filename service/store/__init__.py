"""The stores: the only code that reads and writes the tables (:mod:`service.store.base` says how)."""
