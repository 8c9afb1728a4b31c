"""Python client of the nemf REST service (Neural Motion Fields): sync ``Client`` and asyncio
``AsyncClient``, typed errors carrying the service's problem documents (``NemfProtocolError`` for an
answer that is not what the service sends), retries of 429/503 honouring ``Retry-After``, job progress
from the server-sent event stream (a tqdm bar when tqdm is installed), and total timeouts (a request's
``timeout`` and ``wait``'s bound the whole call, however slowly the server sends: ``RequestTimeout``,
``WaitTimeout``).

Needs only httpx and pydantic: nothing of the service, torch or numpy.
"""

from nemf_client.async_client import AsyncClient
from nemf_client.client import Client
from nemf_client.errors import (
    BadRequest,
    Conflict,
    ConnectionFailed,
    JobCancelled,
    JobFailed,
    NemfError,
    NemfProtocolError,
    NotFound,
    PayloadTooLarge,
    ProblemError,
    RequestTimeout,
    ServerError,
    ServiceUnavailable,
    TooManyRequests,
    Unauthorized,
    UnsupportedMediaType,
    ValidationError,
    WaitTimeout,
)
from nemf_client.models import FieldError, Job, Problem, Progress, ProgressEvent
from nemf_client.retry import NO_RETRY, RetryPolicy

__version__ = "0.1.0"
__all__ = [
    "NO_RETRY",
    "AsyncClient",
    "BadRequest",
    "Client",
    "Conflict",
    "ConnectionFailed",
    "FieldError",
    "Job",
    "JobCancelled",
    "JobFailed",
    "NemfError",
    "NemfProtocolError",
    "NotFound",
    "PayloadTooLarge",
    "Problem",
    "ProblemError",
    "Progress",
    "ProgressEvent",
    "RequestTimeout",
    "RetryPolicy",
    "ServerError",
    "ServiceUnavailable",
    "TooManyRequests",
    "Unauthorized",
    "UnsupportedMediaType",
    "ValidationError",
    "WaitTimeout",
    "__version__",
]
