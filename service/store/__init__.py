"""The design repository, its row mappers, and studies built on it."""
