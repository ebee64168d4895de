"""The design queue: state transitions, the worker process and the pool that owns it."""
