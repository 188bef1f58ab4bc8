"""Drivers: queries, service functions, routes."""
