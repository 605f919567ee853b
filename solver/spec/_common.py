"""What the wire models share: the base model (unknown fields forbidden) and the number types.

JSON has booleans, and pydantic's lax mode reads ``true`` as 1 where a number is expected; the
published schemas do not allow it, so every number field of the requests carries
:data:`NotBool` (last in its ``Annotated``, so that the JSON Schema keeps its bounds), which
refuses a boolean with the field's path, whatever front end reads the request (API, CLI,
worker).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field
from pydantic_core import PydanticCustomError


def _refuse_bool(value):
    if isinstance(value, bool):
        raise PydanticCustomError("number_type", "Input should be a number, not a boolean")
    return value


#: metadata of a number field that refuses JSON booleans (``Annotated[float, Field(...), NotBool]``)
NotBool = BeforeValidator(_refuse_bool)

Int = Annotated[int, NotBool]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False), NotBool]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False), NotBool]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False), NotBool]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)
