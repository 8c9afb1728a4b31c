"""The HTTP service (FastAPI) that serves the nemf_core motion tasks; it translates HTTP to one core
call and back and holds no motion logic of its own. Its endpoints arrive with the service work."""
