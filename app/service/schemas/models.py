"""Model, alias and dataset bodies: the store's records as they are."""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, Field

from app.service.schemas.common import Strict, record_schema
from app.store import AliasRecord, DatasetRecord, ModelRecord, ModelVersionRecord


ModelVersionOut = record_schema(ModelVersionRecord, "ModelVersionOut")
ModelOut = record_schema(ModelRecord, "ModelOut", versions=list[ModelVersionOut])  # type: ignore[valid-type]  # a schema class built at run time


class ModelList(BaseModel):
    models: list[ModelOut]


class AliasIn(Strict):
    version: Annotated[int, Field(ge=1, le=999_999_999)]


AliasOut = record_schema(AliasRecord, "AliasOut")


DatasetOut = record_schema(DatasetRecord, "DatasetOut")


class DatasetList(BaseModel):
    datasets: list[DatasetOut]
