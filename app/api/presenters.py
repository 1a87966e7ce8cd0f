"""Rows to response bodies: a stored plan or attempt as the API shows it."""

from app.api.schemas import AttemptPublic, PlanLinksPublic, PlanPublic
from app.core.config import Settings
from app.domain import Attempt, PlanOutcome, PlanRequest
from app.resources import PlanState, plan_resource
from app.storage.models import Plan, PlanAttempt
from app.storage.viewer_tokens import issue_viewer_token

_ATTEMPT_FIELDS = set(Attempt.model_fields)


def plan_path(plan_id: str, root_path: str = "") -> str:
    return f"{root_path}/plans/{plan_id}"


def viewer_url(settings: Settings, plan_id: str, owner_key_id: str | None) -> str | None:
    """The replay page's link; with `T3_VIEWER_TOKEN_SECRET` set it carries a short-lived signed token
    (`app.storage.viewer_tokens`) that lets the page show this plan, and only to holders of the link."""
    if not settings.viewer_url:
        return None
    separator = "&" if "?" in settings.viewer_url else "?"
    url = f"{settings.viewer_url}{separator}plan={plan_id}"
    if settings.viewer_token_secret is not None:
        token = issue_viewer_token(
            settings.viewer_token_secret.get_secret_value(), plan_id, owner_key_id, valid_s=settings.viewer_token_seconds
        )
        url += f"&token={token}"
    return url


def plan_public(plan: Plan, settings: Settings, *, root_path: str = "", geometry: bool = True) -> PlanPublic:
    """The plan resource; `geometry=False` leaves out waypoints and trajectory (list pages)."""
    outcome = PlanOutcome.model_validate(plan.outcome) if plan.outcome else None
    path = plan_path(plan.id, root_path)
    state = PlanState(
        id=plan.id,
        status=plan.status,
        stage=plan.stage,
        stl=plan.stl,
        cancel_requested=plan.cancel_requested,
        attempts=plan.attempts_count,
        best_attempt=_best_attempt_seq(plan, outcome),
        llm_calls=plan.llm_calls,
        prompt_tokens=plan.prompt_tokens,
        completion_tokens=plan.completion_tokens,
        rho=plan.rho,
        reason=plan.reason,
        created_at=plan.created_at,
        updated_at=plan.updated_at,
        started_at=plan.started_at,
        finished_at=plan.finished_at,
        viewer_url=viewer_url(settings, plan.id, plan.owner_key_id),
        links=PlanLinksPublic(
            self=path, attempts=f"{path}/attempts", events=f"{path}/events", cancel=f"{path}/cancel",
            scenario=scenario_path(plan.scenario, plan.scenario_version, root_path),
        ),
    )
    resource = plan_resource(
        PlanRequest.model_validate(plan.request), outcome, state, geometry=geometry, resource_type=PlanPublic
    )
    return resource.model_copy(update={"scenario_version": plan.scenario_version, "scenario_hash": plan.scenario_hash})


def scenario_path(name: str, version: int | None, root_path: str = "") -> str:
    """A scenario's path; with a version, that version's (a user's scenario)."""
    return f"{root_path}/scenarios/{name}" + (f"?version={version}" if version is not None else "")


def _best_attempt_seq(plan: Plan, outcome: PlanOutcome | None) -> int | None:
    """The outcome's best attempt as a `seq`: the outcome counts the last run only, and the runs before
    it (a worker that died or was stopped) recorded the first `attempts_count - outcome.attempts`."""
    if outcome is None or outcome.best_attempt is None:
        return None
    return outcome.best_attempt + max(0, plan.attempts_count - outcome.attempts)


def attempt_public(row: PlanAttempt) -> AttemptPublic:
    recorded = {key: value for key, value in (row.data or {}).items() if key in _ATTEMPT_FIELDS}
    recorded.setdefault("stage", row.stage)
    recorded.setdefault("verdict", row.verdict)
    recorded.setdefault("index", row.seq)
    recorded.setdefault("backend", "unknown")
    return AttemptPublic.model_validate(
        {**recorded, "id": row.id, "seq": row.seq, "run": row.run, "created_at": row.created_at}
    )
