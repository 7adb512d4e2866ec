"""Small facts every layer needs, each written once: number validation (:mod:`.numbers`), sign
extension (:mod:`.bits`), atomic file writes (:mod:`.files`) and transactional output folders
(:mod:`.staging`).

A leaf package: it imports nothing of the project (only the standard library), so ``hdl``,
``dsp``, ``firmware_model`` and ``sim`` may all import it.
"""

from deltaservo.common.bits import sign_extend
from deltaservo.common.files import write_bytes_atomic, write_text_atomic
from deltaservo.common.numbers import is_int, require_int, require_number
from deltaservo.common.staging import StagedOutput, check_output_folder

__all__ = [
    "sign_extend",
    "write_bytes_atomic",
    "write_text_atomic",
    "is_int",
    "require_int",
    "require_number",
    "StagedOutput",
    "check_output_folder",
]
