"""Adaptations (a driver's deltas): queries, service functions, routes, the worker pool."""
