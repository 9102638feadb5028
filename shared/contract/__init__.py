"""The message contract: keys and key matching (``keys``), typed messages (``messages``), wire
codec (``codec``), conversions to the model's types (``convert``), the sensing actions
(``actions``)."""

from shared.contract.codec import Known, decode, decode_any, encode
from shared.contract.errors import ContractError

__all__ = ["ContractError", "Known", "decode", "decode_any", "encode"]
