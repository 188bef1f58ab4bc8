"""Background jobs: the runner (rows, claims), the queue, fleet re-adaptation, the worker
process, the job service functions and routes."""
