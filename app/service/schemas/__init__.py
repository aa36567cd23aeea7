"""Request and response bodies (pydantic) of the HTTP API, one module per resource; docs/api.md
shows examples.

A response that is a record as it is (a map, a dataset, a model version or an alias of
:mod:`app.store`, a job of :mod:`app.jobs`) is built from the record (:func:`record_schema`):
its fields are declared once, on the record. The plan options are ``planner.options.PlanOptions``'
fields (:mod:`app.service.schemas.plans`)."""

from app.service.schemas.common import Strict, record_schema
from app.service.schemas.costmaps import CostmapIn, CostmapList, CostmapOut, CostStats, MapSource
from app.service.schemas.jobs import MAX_ENSEMBLE, JobIn, JobList, JobOut
from app.service.schemas.maps import Base64Layer, GridMapIn, LayerStats, MapIn, MapList, MapOut
from app.service.schemas.models import AliasIn, AliasOut, DatasetList, DatasetOut, ModelList, ModelOut, ModelVersionOut
from app.service.schemas.plans import MultiPlanOut, PlanIn, PlanOut, PlanStats, Point
from app.service.schemas.robots import RobotIn, RobotList, RobotOut
from app.service.schemas.service import Live, Ready, SessionIn, SessionOut

__all__ = ["MAX_ENSEMBLE", "AliasIn", "AliasOut", "Base64Layer", "CostStats", "CostmapIn", "CostmapList", "CostmapOut",
           "DatasetList", "DatasetOut", "GridMapIn", "JobIn", "JobList", "JobOut", "LayerStats", "Live", "MapIn",
           "MapList", "MapOut", "MapSource", "ModelList", "ModelOut", "ModelVersionOut", "MultiPlanOut", "PlanIn",
           "PlanOut", "PlanStats", "Point", "Ready", "RobotIn", "RobotList", "RobotOut", "SessionIn", "SessionOut",
           "Strict", "record_schema"]
