"""Jobs: the spec a job carries, the pure function that runs one, the SQLite store and the worker pool.

``runner.run_job`` is the only place a job touches the model; a Celery or Ray worker could call it with
the same spec dictionaries that the store holds.
"""
