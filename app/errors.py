"""Service errors: each becomes an HTTP answer {"detail": ..., "code": ...}."""


class ServiceError(Exception):
    status = 400

    def __init__(self, detail: str, code: str) -> None:
        super().__init__(detail)
        self.detail = detail
        self.code = code


class NotFound(ServiceError):
    status = 404


class Conflict(ServiceError):
    status = 409


class Unprocessable(ServiceError):
    status = 422


class PayloadTooLarge(ServiceError):
    status = 413


class Busy(ServiceError):
    status = 429
