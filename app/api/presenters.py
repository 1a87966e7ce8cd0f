"""Rows to response bodies: a stored plan or attempt as the API shows it, as JSON bytes built once per
request, and the ETags that name a plan's and its attempts' current versions without building them."""

import hashlib
import json
import threading
import time
from collections import OrderedDict

from app.api.schemas import AttemptPublic, PlanLinksPublic, PlanPublic
from app.core.config import Settings
from app.domain import Attempt, PlanOutcome, PlanRequest
from app.resources import PlanState, plan_resource
from app.storage.models import Plan, PlanAttempt
from app.storage.plans import PlanVersion
from app.core.viewer_tokens import issue_viewer_token

_ATTEMPT_FIELDS = set(Attempt.model_fields)
_GEOMETRY = ("waypoints", "timed_waypoints", "trajectory")  # left out of list pages: not validated for them


def plan_path(plan_id: str, root_path: str = "") -> str:
    return f"{root_path}/plans/{plan_id}"


def viewer_url(settings: Settings, plan_id: str, owner_key_id: str | None) -> str | None:
    """The replay page's link; with `T3_VIEWER_TOKEN_SECRET` set it carries a short-lived signed token
    (`app.core.viewer_tokens`) that lets the page show this plan, and only to holders of the link."""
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
    stored = plan.outcome if geometry or not plan.outcome else {k: v for k, v in plan.outcome.items() if k not in _GEOMETRY}
    outcome = PlanOutcome.model_validate(stored) if stored else None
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


def plan_json(plan: Plan, settings: Settings, *, root_path: str = "") -> bytes:
    return plan_public(plan, settings, root_path=root_path).model_dump_json().encode()


class PlanJsonCache:
    """Plan JSON by ETag (which names the bytes exactly), the most recently used kept up to `max_bytes`:
    pollers of one plan share one build per version. Used from the thread pool, hence the lock."""

    def __init__(self, max_bytes: int = 32 * 1024 * 1024) -> None:
        self.max_bytes = max_bytes
        self._bodies: OrderedDict[str, bytes] = OrderedDict()
        self._size = 0
        self._lock = threading.Lock()

    def get(self, etag: str) -> bytes | None:
        with self._lock:
            body = self._bodies.get(etag)
            if body is not None:
                self._bodies.move_to_end(etag)
            return body

    def put(self, etag: str, body: bytes) -> None:
        if len(body) > self.max_bytes:
            return
        with self._lock:
            if etag in self._bodies:
                return
            self._bodies[etag] = body
            self._size += len(body)
            while self._size > self.max_bytes:
                _, dropped = self._bodies.popitem(last=False)
                self._size -= len(dropped)


def plans_page_json(items: list[bytes], count: int, next_cursor: str | None) -> bytes:
    """A `PlansPublic` page from its items' JSON, each built (or cached) on its own."""
    return b'{"data":[%s],"count":%d,"next_cursor":%s}' % (b",".join(items), count, json.dumps(next_cursor).encode())


def version_of(plan: Plan) -> PlanVersion:
    return PlanVersion(plan.status, plan.updated_at, plan.attempts_count, plan.cancel_requested, plan.stage)


# Bumped when the plan resource's shape changes, so that clients' ETags of the old shape stop matching.
_RESOURCE_REVISION = "1"


def plan_etag(plan_id: str, version: PlanVersion, settings: Settings, *, root_path: str = "", now: float | None = None) -> str:
    """The strong ETag of `GET /plans/{id}` at `version`: every write to the plan's row changes its
    `updated_at` (a field of the resource), so equal ETags mean equal bytes. Besides the row, the
    bytes depend on the links' root path and the viewer link; a signed viewer link changes at each
    token, so the ETag changes every half token lifetime: a client that revalidates always holds a
    link with at least half its lifetime left."""
    parts = [_RESOURCE_REVISION, plan_id, root_path, *_version_parts(version), settings.viewer_url or ""]
    if settings.viewer_url and settings.viewer_token_secret is not None:
        secret = settings.viewer_token_secret.get_secret_value()
        half_life = settings.viewer_token_seconds / 2
        parts += [hashlib.sha256(b"etag\0" + secret.encode()).hexdigest(), str(int((now or time.time()) // half_life))]
    return _etag(parts)


def attempts_etag(plan_id: str, version: PlanVersion, query: tuple) -> str:
    """The ETag of one page of `GET /plans/{id}/attempts`: attempts are only ever added, each with the
    plan's `attempts_count` raised in the same transaction."""
    return _etag([_RESOURCE_REVISION, "attempts", plan_id, str(version.attempts_count), *map(repr, query)])


def _version_parts(version: PlanVersion) -> list[str]:
    return [version.status, version.updated_at.isoformat(), str(version.attempts_count),
            str(version.cancel_requested), version.stage or ""]


def _etag(parts: list[str]) -> str:
    return '"' + hashlib.blake2b("\0".join(parts).encode(), digest_size=12).hexdigest() + '"'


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
