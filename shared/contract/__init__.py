"""The message contract: keys (``keys``), typed messages (``messages``), wire codec (``codec``)."""

from shared.contract.codec import Known, decode, decode_any, encode
from shared.contract.errors import ContractError

__all__ = ["ContractError", "Known", "decode", "decode_any", "encode"]
