"""Registered artifacts and the active model: queries, service functions, routes."""
