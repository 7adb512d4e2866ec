"""Kept for imports written before :mod:`deltaservo.common` existed: atomic writes live in
:mod:`deltaservo.common.files`."""

from deltaservo.common.files import write_bytes_atomic, write_text_atomic

__all__ = ["write_bytes_atomic", "write_text_atomic"]
