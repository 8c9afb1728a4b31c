"""The HTTP service (FastAPI) that serves the nemf_core motion tasks; it translates HTTP to one core
call and back and holds no motion logic of its own.

- ``settings``: typed settings from ``NEMF_*`` environment variables.
- ``app``: ``create_app(settings)``; its lifespan opens the job store and starts the worker pool.
- ``routes/``: one module per resource (tasks, jobs, model, health); ``schemas``: request/response models;
  ``body``: size-limited, strict JSON bodies; ``problems``: the one error format (RFC 9457).
- ``jobs/``: ``spec`` (a job as plain JSON), ``runner.run_job`` (the one function that calls the model),
  ``store`` (SQLite), ``worker`` (one process's loop) and ``pool`` (the supervised processes).
"""
