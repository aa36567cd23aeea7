"""Robot profiles: window (and its frame), channels, resolution, cost methods, footprint,
default model. A custom robot's profile is what its training and transfer jobs use."""

from __future__ import annotations

from fastapi import APIRouter, Depends, Path
from fastapi.responses import JSONResponse

from app.refs import NAME_PATTERN
from app.service.context import Context, get_context
from app.service.schemas import RobotIn, RobotList, RobotOut
from costmodel.core.errors import TerrexError
from costmodel.io.profiles import profile_from_dict
from costmodel.core.robots import ROBOTS, RobotProfile

router = APIRouter(prefix="/v1/robots", tags=["robots"])
RobotName = Path(pattern=f"^{NAME_PATTERN}$")


def checked_profile(name: str, body: RobotIn) -> RobotProfile:
    """The profile of a PUT, checked by the core's rules; a built-in robot's given fields must
    be its own (only its default model may change)."""
    from costmodel.model.network import MAX_WINDOW  # (torch: loaded on the first PUT, not at start)

    given = body.model_dump(mode="json", exclude={"default_model"}, exclude_none=True)
    profile = profile_from_dict(name, given)
    if profile.window > MAX_WINDOW:
        raise TerrexError(f"window: {profile.window} cells is more than the network's {MAX_WINDOW}")
    if name in ROBOTS:
        builtin, asked = ROBOTS[name].to_dict(), profile.to_dict()
        changed = [key for key in sorted(body.model_fields_set - {"default_model"}) if asked[key] != builtin[key]]
        if changed:
            raise TerrexError(f"{name} is a built-in robot: its profile is fixed ({changed[0]} is "
                              f"{builtin[changed[0]]!r}); a PUT may change only its default_model")
        return ROBOTS[name]
    return profile


@router.get("", response_model=RobotList)
def list_robots(ctx: Context = Depends(get_context)) -> dict:
    return {"robots": [record.to_dict() for record in ctx.store.list_robots()]}


@router.get("/{robot}", response_model=RobotOut)
def get_robot(robot: str = RobotName, ctx: Context = Depends(get_context)) -> dict:
    return ctx.store.get_robot(robot).to_dict()


@router.put("/{robot}", response_model=RobotOut, responses={201: {"model": RobotOut}},
            summary="Create or replace a robot profile")
def put_robot(body: RobotIn, robot: str = RobotName, ctx: Context = Depends(get_context)):
    profile, created = ctx.store.put_robot(checked_profile(robot, body), body.default_model)
    return JSONResponse(RobotOut.model_validate(profile.to_dict()).model_dump(mode="json"), status_code=201 if created else 200)
