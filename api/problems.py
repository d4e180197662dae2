"""RFC 9457 problem details: every error the service answers, in one shape.

An error response has the media type ``application/problem+json`` and the
members ``type`` (a URI reference, ``/problems/<slug>``, which this service
serves as a short page), ``title``, ``status``, ``detail`` and ``instance``
(the request path), plus, where known, ``field`` (the JSON path of the
offending value, e.g. ``terrain.surfaces[2] (id 'step').vertices``), ``pointer``
(the same as an RFC 6901 JSON pointer, ``/terrain/surfaces/2/vertices``),
``source`` (``request`` or the bundled terrain it came from), ``errors`` (every
validation error when there are several) and ``request_id``. Never a
traceback.
"""

from __future__ import annotations

import re
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

PROBLEM_MEDIA_TYPE = "application/problem+json"

# slug -> (title, what it means and what to do)
PROBLEM_TYPES: dict[str, tuple[str, str]] = {
    "malformed-json": ("Malformed JSON", "The request body is not valid JSON (RFC 8259). NaN and Infinity are not "
                       "JSON numbers."),
    "invalid-input": ("Invalid input", "The request is well-formed JSON but a value cannot be used: a wrong type, "
                      "a value out of range, an unknown robot or terrain, or a terrain surface the validator "
                      "refuses. 'field' and 'pointer' name the value."),
    "too-large": ("Content too large", "The request body is over the server's limit (GAITPLAN_MAX_BODY_BYTES)."),
    "limit-exceeded": ("Limit exceeded", "The inline terrain has more surfaces, or a surface more vertices, than "
                       "this server accepts (GAITPLAN_MAX_SURFACES, GAITPLAN_MAX_VERTICES)."),
    "unsupported-media-type": ("Unsupported media type", "Send the body as application/json."),
    "unauthorized": ("Unauthorized", "This server needs an API key: send it as 'Authorization: Bearer <key>'. "
                     "Ask the server's operator for a key (GAITPLAN_API_KEYS_FILE)."),
    "not-found": ("Not found", "No such resource: check the name or the job id."),
    "method-not-allowed": ("Method not allowed", "This resource does not support that HTTP method."),
    "conflict": ("Conflict", "The resource is not in a state that allows this (e.g. cancelling a finished job, "
                 "viewing a job without a plan)."),
    "queue-full": ("Queue full", "Every worker is busy and the queue is full; retry after the Retry-After "
                   "header's seconds, or submit a job (POST /v1/jobs)."),
    "solve-deadline": ("Solve deadline exceeded", "The solve ran past its time limit plus the server's grace "
                       "(GAITPLAN_SOLVE_GRACE_S) and was stopped. Lower the footsteps or the time limit."),
    "shutting-down": ("Shutting down", "The server is stopping; retry on its successor. Accepted jobs are kept."),
    "worker-crashed": ("Solver worker crashed", "The process solving this request died; the service "
                       "replaced it. Please report the request."),
    "internal-error": ("Internal error", "An unexpected error; the server log has the traceback under this "
                       "request_id. Please report it."),
    "http-error": ("HTTP error", "A generic HTTP error."),
}


class ProblemDetail(BaseModel):
    """An RFC 9457 problem details object."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(description="URI reference naming the problem type, e.g. /problems/invalid-input")
    title: str = Field(description="short summary of the problem type")
    status: int = Field(description="HTTP status code")
    detail: str = Field(description="what went wrong in this request, and what to do")
    instance: str | None = Field(default=None, description="the request path")
    field: str | None = Field(default=None, description="JSON path of the offending value")
    pointer: str | None = Field(default=None, description="RFC 6901 JSON pointer of the offending value")
    source: str | None = Field(default=None, description="where the value came from: request or a bundled terrain")
    errors: list[dict[str, Any]] | None = Field(default=None, description="every validation error: "
                                                "[{field, pointer, reason}]")
    request_id: str | None = Field(default=None, description="the X-Request-ID of the request")


class ApiProblem(Exception):
    """Raised by routes and services; the app answers it as problem details."""

    def __init__(self, status: int, slug: str, detail: str, *, headers: dict[str, str] | None = None,
                 **extra: Any) -> None:
        super().__init__(detail)
        self.status = status
        self.slug = slug
        self.detail = detail
        self.headers = headers or {}
        self.extra = {k: v for k, v in extra.items() if v is not None}


def problem_body(status: int, slug: str, detail: str, instance: str | None = None,
                 request_id: str | None = None, **extra: Any) -> dict[str, Any]:
    """The problem details object as a JSON-able dict."""
    title = PROBLEM_TYPES.get(slug, PROBLEM_TYPES["http-error"])[0]
    body: dict[str, Any] = {"type": f"/problems/{slug}", "title": title, "status": status,
                            "detail": " ".join(str(detail).split())}
    if instance:
        body["instance"] = instance
    body.update({k: v for k, v in extra.items() if v is not None})
    if request_id:
        body["request_id"] = request_id
    return body


_ID_TAG = re.compile(r" \(id '.*?'\)")
_INDEX = re.compile(r"\[(\d+)\]")


def json_pointer(path: str) -> str:
    """``terrain.surfaces[2] (id 'a').vertices[0]`` -> ``/terrain/surfaces/2/vertices/0``."""
    if not path:
        return ""
    clean = _INDEX.sub(r".\1", _ID_TAG.sub("", path))
    parts = [p for p in clean.split(".") if p]
    return "".join("/" + p.replace("~", "~0").replace("/", "~1") for p in parts)


def problem_responses(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for error codes, answered as problem+json."""
    described = {
        400: "malformed JSON", 401: "no API key or an unknown one (when the server requires keys)",
        404: "not found", 409: "conflict with the resource's state",
        413: "request body over the size limit", 415: "body is not application/json",
        422: "invalid input (the field and the reason), or an inline terrain over a count limit", 500: "internal error",
        503: "queue full (see Retry-After), or the server is shutting down", 504: "solve deadline exceeded",
    }
    out: dict[int | str, dict[str, Any]] = {}
    for code in codes:
        entry: dict[str, Any] = {
            "description": described.get(code, "error"),
            "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemDetail"}}},
        }
        if code == 503:
            entry["headers"] = {"Retry-After": {"description": "seconds to wait before retrying",
                                                "schema": {"type": "integer"}}}
        if code == 401:
            entry["headers"] = {"WWW-Authenticate": {"description": "Bearer (RFC 6750)",
                                                     "schema": {"type": "string"}}}
        out[code] = entry
    return out
