"""REST routes, all under /api/v1."""
