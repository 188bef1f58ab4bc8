"""`python -m bench --only reliability` (or `python -m bench.reliability`): the service's
reliability and security, measured on real servers started as a user starts them; writes
reports/reliability.json and .md. Every loop is bounded in count and time."""
