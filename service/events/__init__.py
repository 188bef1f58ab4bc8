"""A driver's stored events: queries, service functions, routes."""
