"""One error body everywhere: {"detail": "...", "code": "...", "fields": [...]?}."""

import logging

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.errors import ServiceError
from app.services.recipes import InvalidParams

log = logging.getLogger(__name__)
HTTP_CODES = {404: "not_found", 405: "method_not_allowed", 413: "payload_too_large"}


def _body(detail: str, code: str, fields: list[dict[str, object]] | None = None) -> dict:
    body: dict[str, object] = {"detail": detail, "code": code}
    if fields:
        body["fields"] = fields
    return body


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ServiceError)
    async def service_error(_: Request, exc: ServiceError) -> JSONResponse:
        fields = exc.fields if isinstance(exc, InvalidParams) else None
        return JSONResponse(_body(exc.detail, exc.code, fields), status_code=exc.status)

    @app.exception_handler(RequestValidationError)
    async def validation_error(_: Request, exc: RequestValidationError) -> JSONResponse:
        fields = [
            {"field": ".".join(str(p) for p in e["loc"] if p != "body"), "message": e["msg"]}
            for e in exc.errors()
        ]
        detail = "invalid request: " + "; ".join(f"{f['field']}: {f['message']}" for f in fields)
        return JSONResponse(_body(detail, "validation_error", fields), status_code=422)

    @app.exception_handler(Exception)
    async def internal_error(_: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error", exc_info=exc)
        return JSONResponse(
            _body(
                f"internal error ({type(exc).__name__}); the server log has the details",
                "internal_error",
            ),
            status_code=500,
        )

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = HTTP_CODES.get(exc.status_code, f"http_{exc.status_code}")
        return JSONResponse(_body(str(exc.detail), code), status_code=exc.status_code)
