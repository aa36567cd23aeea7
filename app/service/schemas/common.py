"""What the request and response bodies share: strict bodies, records as response models, the
patterns of ids, names and model references."""

from __future__ import annotations

import dataclasses
from typing import Annotated, Any, Literal, get_type_hints

from pydantic import BaseModel, ConfigDict, Field, create_model

from app.refs import ALIAS_PATTERN, BUILTIN_PATTERN, NAME_PATTERN
from costmodel import COST_METHODS

Sha256 = Annotated[str, Field(pattern=r"^[0-9a-f]{64}$", description="sha256 hex id")]
Name = Annotated[str, Field(pattern=f"^{NAME_PATTERN}$")]
Alias = Annotated[str, Field(pattern=f"^{ALIAS_PATTERN}$")]
Ref = Annotated[str, Field(pattern=f"^{NAME_PATTERN}(@({ALIAS_PATTERN}|[1-9][0-9]{{0,8}}))?$",
                           description="model reference: name, name@version or name@alias",
                           examples=["scarab2@default", "scarab2@3"])]
ModelSource = Annotated[str, Field(
    pattern=f"^({BUILTIN_PATTERN}|{NAME_PATTERN}(@({ALIAS_PATTERN}|[1-9][0-9]{{0,8}}))?)$",
    description="model reference (name, name@version, name@alias) or builtin:geometric (needs robot)",
    examples=["scarab2@default", "builtin:geometric"])]
Heading = Annotated[Literal["min", "all"] | Annotated[int, Field(ge=0, le=4095)], Field(
    description="heading bins of a heading-aware model: min (the least cost over the bins), a bin index k "
                "(heading 360k/K degrees from +x), or all ([K, H, W]: npy only)")]
LayerName = Annotated[str, Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.-]{0,63}$")]
CostMethod = Literal[COST_METHODS]  # type: ignore[valid-type]  # a Literal of a tuple constant, valid at run time
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


def record_schema(record: type, name: str, **types: Any) -> type[BaseModel]:
    """The response model ``name`` (its name in the OpenAPI document) of the frozen dataclass
    ``record``: its fields in order, each with its type (or the one ``types`` gives it, such
    as a nested record's schema), its default and its description
    (``app.store.base.described``)."""
    hints = get_type_hints(record)
    fields: dict[str, Any] = {}
    for field in dataclasses.fields(record):
        default: dict[str, Any] = ({"default_factory": field.default_factory}
                                   if field.default_factory is not dataclasses.MISSING
                                   else {"default": ... if field.default is dataclasses.MISSING else field.default})
        fields[field.name] = (types.get(field.name, hints[field.name]),
                              Field(description=field.metadata.get("description"), **default))
    return create_model(name, __module__=__name__, **fields)
