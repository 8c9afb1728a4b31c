"""HTTP routes, one module per resource: task submission, jobs, the model, health."""
