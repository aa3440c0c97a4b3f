"""Reading untrusted CSV text (a CMM's report, a robot's log): UTF-8 with or without a BOM,
comma or semicolon separated (a semicolon file often writes decimal commas), every problem
an InvalidInput naming what and where."""

import csv
import io
from collections.abc import Iterator

from measurement.errors import InvalidInput


def decoded(content: bytes, what: str, max_bytes: int) -> str:
    """The text of ``content``; InvalidInput for too many bytes, not UTF-8, or binary."""
    if not isinstance(content, bytes | bytearray):
        raise InvalidInput(f"the {what} must be given as bytes")
    if len(content) > max_bytes:
        raise InvalidInput(
            f"the {what} is {len(content)} bytes, more than {max_bytes} "
            f"({max_bytes / 2**20:g} MB): export only what the job needs"
        )
    try:
        text = bytes(content).decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidInput(
            f"the {what} is not UTF-8 text (byte {exc.start}): export it as CSV in UTF-8"
        ) from None
    if "\x00" in text:
        raise InvalidInput(f"the {what} is not text (a CSV file is expected)")
    return text


def delimiter(text: str) -> str:
    """';' where the header row has more semicolons than commas, else ','."""
    header = next((line for line in text.splitlines() if line.strip()), "")
    return ";" if header.count(";") > header.count(",") else ","


def rows(text: str, what: str) -> Iterator[tuple[int, list[str]]]:
    """(line number, fields) of every row that is not blank; InvalidInput where the text is
    not readable as CSV (a stray carriage return, a field too long)."""
    reader = csv.reader(io.StringIO(text, newline=""), delimiter=delimiter(text))
    try:
        for row in reader:
            if any(field.strip() for field in row):
                yield reader.line_num, row
    except csv.Error as exc:
        raise InvalidInput(f"{what} line {reader.line_num}: not readable as CSV ({exc})") from None


def number(text: str, decimal_comma: bool) -> float:
    """float of a field (ValueError where it is none), decimal commas read as points."""
    return float(text.replace(",", ".") if decimal_comma else text)
