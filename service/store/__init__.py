"""Queries and writes behind the routes, one module per kind of row."""
