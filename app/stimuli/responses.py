"""File responses for media (the researchers' /media and the participants' videos): HTTP Range as
Starlette serves it, except that a Range header that is not a valid range set (a reversed range,
`bytes=100-50`) is ignored and the whole file is sent, as RFC 9110 (section 14.2) allows, instead
of a 400."""

from __future__ import annotations

from starlette.datastructures import Headers
from starlette.responses import FileResponse, MalformedRangeHeader, RangeNotSatisfiable
from starlette.types import Receive, Scope, Send


class MediaFileResponse(FileResponse):
    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        http_range = Headers(scope=scope).get("range")
        if http_range is not None and self.stat_result is not None:
            try:
                self._parse_range_header(http_range, self.stat_result.st_size)
            except MalformedRangeHeader:
                scope = {**scope, "headers": [(k, v) for k, v in scope["headers"]
                                              if k.lower() != b"range"]}
            except RangeNotSatisfiable:
                pass  # a range beyond the file: Starlette's 416 with the file's size
        await super().__call__(scope, receive, send)
