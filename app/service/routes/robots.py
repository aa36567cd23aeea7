"""Robot profiles: window, channels, resolution, cost methods, footprint, default model."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path
from fastapi.responses import JSONResponse

from app.refs import NAME_PATTERN
from app.service.context import Context, get_context
from app.service.schemas import RobotIn, RobotList, RobotOut

router = APIRouter(prefix="/v1/robots", tags=["robots"])
RobotName = Path(pattern=f"^{NAME_PATTERN}$")


@router.get("", response_model=RobotList)
def list_robots(ctx: Context = Depends(get_context)) -> dict:
    return {"robots": ctx.store.list_robots()}


@router.get("/{robot}", response_model=RobotOut)
def get_robot(robot: str = RobotName, ctx: Context = Depends(get_context)) -> dict:
    return ctx.store.get_robot(robot)


@router.put("/{robot}", response_model=RobotOut, responses={201: {"model": RobotOut}},
            summary="Create or replace a robot profile")
def put_robot(body: RobotIn, robot: str = RobotName, ctx: Context = Depends(get_context)):
    profile, created = ctx.store.put_robot(robot, body.model_dump(mode="json"))
    return JSONResponse(RobotOut.model_validate(profile).model_dump(mode="json"), status_code=201 if created else 200)
