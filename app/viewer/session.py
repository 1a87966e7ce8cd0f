"""One browser tab's replay: its GUI (plan and attempt pickers, player, side panel) and its own scene.

Every tab gets a `ReplaySession` from `on_client_connect`, so tabs pick plans and play independently.
What a tab may see is decided once, from its link, before anything is listed (`app.viewer.access`).
All state changes go through `self._lock`: viser calls the GUI callbacks from its thread pool, the
viewer's poll thread delivers live updates and its player thread advances the time.
"""

from __future__ import annotations

import json
import threading
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass

import viser

from app.domain import Pose
from app.scenarios import Scenario, ScenarioError
from app.viewer import scene as draw
from app.viewer.access import Access, KeyAccess, OpenAccess, PageLink, Refused
from app.viewer.panel import (
    LOADING_MARKDOWN, attempt_label, cannot_draw_markdown, details_markdown, legend_html, no_plans_markdown,
    not_found_markdown, plan_label, refused_markdown,
)
from app.viewer.replay import Track, Violation, start_pose, track_of, trajectory_track, violations_of
from app.viewer.source import AttemptRecord, Changes, PlanRecord, PlanSource, PlanSummary

SPEEDS = {"0.5x": 0.5, "1x": 1.0, "2x": 2.0, "4x": 4.0}
NO_PLANS = "(no plans yet)"
NO_PLAN_SHOWN = "(choose a plan)"
NO_ATTEMPTS = "(no attempts yet)"
NO_ACCESS = "(needs a plan link)"
OUTCOME = "final trajectory (outcome)"
PLAN_LIMIT = 50
_LINK_KEY = "t3-page-link"


@dataclass(frozen=True)
class Shown:
    """What the scene shows now (read by tests and the player)."""

    plan_id: str | None
    attempt_seq: int | None  # None: the outcome's trajectory or nothing
    track: Track | None
    violations: tuple[Violation, ...]


# After a map is drawn, the labels' frame is nudged at these moments (seconds): each nudge makes the browser
# draw frames, so labels whose glyphs were still being prepared show without a mouse move (`draw.nudge_labels`).
LABEL_NUDGES_S = (0.3, 0.8, 1.5, 3.0, 6.0)


class ReplaySession:
    def __init__(
        self, client: viser.ClientHandle, source: PlanSource, scenario_for: Callable[[PlanRecord], Scenario],
    ) -> None:
        """`scenario_for` resolves the map a plan was planned on (`ViewerServer.scenario_for`)."""
        self.client = client
        self.scene = client.scene
        self.gui = client.gui
        self._source = source
        self._scenario_for = scenario_for
        self._lock = threading.RLock()
        self._plans: dict[str, str] = {}  # dropdown label -> plan id
        self._attempt_options: dict[str, int | None] = {}
        self._plan: PlanRecord | None = None
        self._attempts: list[AttemptRecord] = []
        self._map: Scenario | None = None  # the map drawn now
        self._nudges: list[float] = []  # when (time.monotonic()) the labels are nudged next
        self._follow_newest = True  # until the user picks an attempt, live updates show the newest one
        self._follow_new_plans = False  # set by `open` for a tab without a ?plan= link
        self.access: Access | None = None  # decided by the server from the tab's link; nothing is listed before
        self._own = threading.local()  # .updating: this thread is assigning GUI values, not the user
        self.shown = Shown(None, None, None, ())
        self.playing = False
        self._clock = time.monotonic()  # when the replay last moved on
        self.closed = False  # the tab went away: nothing more is sent to it
        self.opened = threading.Event()  # set once `open` has drawn the tab's first content
        self._build_gui()
        draw.draw_robot(self.scene)

    # --- GUI ---------------------------------------------------------------------------------------

    def _build_gui(self) -> None:
        gui = self.gui
        with gui.add_folder("Plan"):
            self.plan_dropdown = gui.add_dropdown("Plan", (NO_PLANS,))
            self.attempt_dropdown = gui.add_dropdown("Attempt", (NO_ATTEMPTS,))
        with gui.add_folder("Replay"):
            self.play_button = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
            self.speed_dropdown = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value="1x")
            self.time_slider = gui.add_slider("Time (s)", min=0.0, max=1.0, step=0.05, initial_value=0.0)
            self.time_text = gui.add_markdown("Nothing to replay yet.")
            self.legend = gui.add_html(legend_html(None))
        self.details = gui.add_markdown(LOADING_MARKDOWN)
        self._enable_player(False)

        self.plan_dropdown.on_update(lambda _: self._user(lambda: self._pick_plan_label(self.plan_dropdown.value)))
        self.attempt_dropdown.on_update(lambda _: self._user(self._pick_attempt_label))
        self.play_button.on_click(lambda _: self.toggle_play())
        self.time_slider.on_update(lambda _: self._user(lambda: self._show_time(self.time_slider.value)))

    def _user(self, action: Callable[[], None]) -> None:
        # viser runs on_update callbacks of a value assigned from Python in the assigning thread
        if getattr(self._own, "updating", False):
            return
        with self._lock:
            action()

    def _assign(self, handle, **values) -> None:
        self._own.updating = True
        try:
            for name, value in values.items():
                setattr(handle, name, value)
        finally:
            self._own.updating = False

    def _aim_camera(self, scenario: Scenario) -> None:
        # viser connects a tab only after its first camera report, so the camera and its canvas size are known
        camera = self.client.camera
        camera.position, camera.look_at = draw.camera_for(
            scenario, width_px=camera.image_width, height_px=camera.image_height, fov=camera.fov,
        )
        camera.up_direction = (0.0, 0.0, 1.0)

    def _enable_player(self, enabled: bool) -> None:
        self.play_button.disabled = not enabled
        self.time_slider.disabled = not enabled

    # --- plans and attempts --------------------------------------------------------------------------

    def open(self, access: Access) -> None:
        """The tab's first content: the linked plan, a not-found notice, a refusal (`app.viewer.access`),
        or (an open page without a link) the newest plan.

        Nothing is drawn or listed before this, so a `?plan=<id>` link never shows another plan first.
        """
        try:
            self._open(access)
        finally:
            self.opened.set()

    def _open(self, access: Access) -> None:
        with self._lock:
            self.access = access
        if isinstance(access, Refused):
            self._refuse(access)
            return
        self.refresh_plans()
        with self._lock:
            requested = access.plan_id
            if requested is None:
                self._follow_new_plans = True
                if not self.show_plan(None):
                    self.details.content = no_plans_markdown()
            elif not self.show_plan(requested):
                self.details.content = not_found_markdown(requested)
                self.client.add_notification(
                    "Plan not found", f"There is no plan {requested!r} in this database.", color="red",
                    auto_close_seconds=8.0,
                )

    def _refuse(self, refused: Refused) -> None:
        with self._lock:
            self._assign(self.plan_dropdown, options=(NO_ACCESS,), value=NO_ACCESS)
            self.plan_dropdown.disabled = True
            self.attempt_dropdown.disabled = True
            self.details.content = refused_markdown(refused.title, refused.message)
            self.time_text.content = "Nothing to replay without a plan link."
        self.client.add_notification(refused.title, refused.message.replace("`", ""), color="red")

    def _may_see(self, plan: PlanRecord) -> bool:
        return self.access is not None and self.access.may_see(plan.owner_key_id)

    def refresh_plans(self) -> list[PlanSummary]:
        access = self.access
        if not isinstance(access, (OpenAccess, KeyAccess)):
            return []
        plans = self._source.recent_plans(PLAN_LIMIT, of_key=access.key_id if isinstance(access, KeyAccess) else None)
        with self._lock:
            self._plans = {plan_label(p): p.id for p in plans}
            if self.shown.plan_id is not None and self.shown.plan_id not in self._plans.values() and self._plan:
                self._plans[plan_label(self._plan)] = self._plan.id  # older than the list: keep it pickable
            current = next((label for label, pid in self._plans.items() if pid == self.shown.plan_id), None)
            options = tuple(self._plans) or (NO_PLANS,)
            if current is None and self._plans:
                options = (NO_PLAN_SHOWN, *options)  # no other plan's name in the picker before one is shown
            self._assign(self.plan_dropdown, options=options, value=current or options[0])
        return plans

    def show_plan(self, plan_id: str | None) -> bool:
        """Show a plan (None: the newest); False when it does not exist."""
        with self._lock:
            if plan_id is None:
                plan_id = next(iter(self._plans.values()), None)
                if plan_id is None:
                    return False
            plan = self._source.plan(plan_id)
            if plan is None or not self._may_see(plan):
                return False
            if plan_id not in self._plans.values():  # older than the picker's list: add it
                self._plans[plan_label(plan)] = plan_id
            self._follow_newest = True
            self._load(plan, self._source.attempts(plan_id))
            label = next(label for label, pid in self._plans.items() if pid == plan_id)
            self._assign(self.plan_dropdown, options=tuple(self._plans), value=label)
            return True

    def show_attempt(self, seq: int | None) -> None:
        """Show one attempt (None: the outcome's trajectory) and stop following the newest."""
        with self._lock:
            self._follow_newest = False
            self._select(seq)

    def _pick_plan_label(self, label: str) -> None:
        plan_id = self._plans.get(label)
        if plan_id and plan_id != self.shown.plan_id:
            self.show_plan(plan_id)

    def _pick_attempt_label(self) -> None:
        label = self.attempt_dropdown.value
        if label in self._attempt_options:
            self.show_attempt(self._attempt_options[label])

    def _load(self, plan: PlanRecord, attempts: list[AttemptRecord]) -> None:
        self._plan, self._attempts = plan, attempts
        try:
            scenario = self._scenario_for(plan)
        except ScenarioError as exc:
            self._cannot_draw(plan, exc)
            return
        if self._map is None or self._map != scenario:
            with self.client.atomic():
                draw.draw_map(self.scene, scenario)
                draw.draw_robot(self.scene, draw.marker_scale(scenario))
            self._map = scenario
            self._aim_camera(scenario)
            now = time.monotonic()
            self._nudges = [now + delay for delay in LABEL_NUDGES_S]
        options: dict[str, int | None] = {}
        for attempt in attempts:
            options[attempt_label(attempt)] = attempt.seq
        outcome_samples = (plan.outcome or {}).get("trajectory")
        if outcome_samples and not any(a.stage == "trajectory" for a in attempts):
            options[OUTCOME] = None
        self._attempt_options = options
        keep = self.shown.attempt_seq if self.shown.plan_id == plan.id and not self._follow_newest else None
        if keep is None or keep not in options.values():
            keep = self._attempt_to_show()
        self._select(keep, plan_changed=self.shown.plan_id != plan.id)

    def _cannot_draw(self, plan: PlanRecord, problem: Exception) -> None:
        with self.client.atomic():
            for name in ("/map", "/path", "/violations"):
                self.scene.remove_by_name(name)
        self._map = None
        self.shown = Shown(plan.id, None, None, ())
        self._attempt_options = {}
        self._assign(self.attempt_dropdown, options=(NO_ATTEMPTS,))
        self._set_playing(False)
        self._enable_player(False)
        self.legend.content = legend_html(None)
        self._show_time(0.0)
        self.details.content = cannot_draw_markdown(plan, problem)

    def _attempt_to_show(self) -> int | None:
        """What a plan opens on: the newest attempt with a path (a failed plan's best attempt when it has one)."""
        plan = self._plan
        assert plan is not None
        start = self._start()
        best = (plan.outcome or {}).get("best_attempt") if plan.status == "failed" else None
        drawable = [a for a in self._attempts if track_of(a, start, self._v_max()) is not None]
        # a failed plan: its best attempt (the one its reason names; `index` counts within the newest run) when
        # it has a path, else the newest path
        for attempt in reversed(drawable):
            if best is None or attempt.data.get("index", attempt.seq) == best:
                return attempt.seq
        if drawable:
            return drawable[-1].seq
        if OUTCOME in self._attempt_options:
            return None
        return self._attempts[-1].seq if self._attempts else None

    def _start(self) -> Pose:
        assert self._plan is not None and self._map is not None
        return start_pose(self._plan, self._map)

    def _v_max(self) -> float:
        assert self._map is not None
        return float(self._map.robot.v_max)

    def _select(self, seq: int | None, plan_changed: bool = False) -> None:
        plan = self._plan
        assert plan is not None
        scenario = self._map
        assert scenario is not None
        attempt = next((a for a in self._attempts if a.seq == seq), None)
        if attempt is not None:
            track = track_of(attempt, self._start(), self._v_max())
            violations = tuple(violations_of(attempt, track, plan, scenario))
        else:
            track = trajectory_track((plan.outcome or {}).get("trajectory"))
            violations = ()
        changed = plan_changed or seq != self.shown.attempt_seq or track is None or self.shown.track is None \
            or not _same_track(track, self.shown.track)
        if changed:
            with self.client.atomic():
                scale = draw.marker_scale(scenario)
                draw.draw_track(self.scene, track, scale)
                draw.draw_violations(self.scene, violations, scale)
        self.shown = Shown(plan.id, attempt.seq if attempt else None, track, violations)
        label = next((lab for lab, s in self._attempt_options.items() if s == seq), None)
        options = tuple(self._attempt_options) or (NO_ATTEMPTS,)
        self._assign(self.attempt_dropdown, options=options, value=label or options[0])
        if changed:
            duration = track.duration if track is not None else 0.0
            self._assign(self.time_slider, max=max(duration, 0.05), value=0.0)
            self._set_playing(False)
            self._enable_player(duration > 0)
            self.legend.content = legend_html(track, scenario)
            self._show_time(0.0)
        self.details.content = details_markdown(plan, attempt, track, violations, scenario)

    # --- replay --------------------------------------------------------------------------------------

    @property
    def time(self) -> float:
        return float(self.time_slider.value)

    def toggle_play(self) -> None:
        with self._lock:
            track = self.shown.track
            if track is None or track.duration <= 0:
                return
            if not self.playing and self.time >= track.duration - 1e-9:
                self._assign(self.time_slider, value=0.0)
            self._set_playing(not self.playing)

    def _set_playing(self, playing: bool) -> None:
        self.playing = playing
        self._clock = time.monotonic()
        self.play_button.label = "Pause" if playing else "Play"
        self.play_button.icon = viser.Icon.PLAYER_PAUSE if playing else viser.Icon.PLAYER_PLAY

    def advance(self) -> None:
        """Move the replay on by the time since the last step times the chosen speed (the player's tick)."""
        with self._lock:
            track = self.shown.track
            if not self.playing or track is None:
                return
            now = time.monotonic()
            wall_seconds, self._clock = now - self._clock, now
            t = min(self.time + wall_seconds * SPEEDS.get(self.speed_dropdown.value, 1.0), track.duration)
            self._assign(self.time_slider, value=round(t, 6))
            self._show_time(t)
            if t >= track.duration:
                self._set_playing(False)

    def nudge_labels_if_due(self) -> None:
        """The player's tick: nudge the labels when the next moment in `LABEL_NUDGES_S` has come."""
        with self._lock:
            if self.closed or not self._nudges or time.monotonic() < self._nudges[0]:
                return
            self._nudges.pop(0)
            draw.nudge_labels(self.scene, len(self._nudges))

    def _show_time(self, t: float) -> None:
        track = self.shown.track
        if track is None:
            if self._plan is not None and self._map is not None:  # no path: the robot where it starts
                start = self._start()
                draw.place_robot(self.scene, start.x, start.y, start.theta)
                self.time_text.content = "Nothing to replay for this attempt; the robot is at its start."
            else:
                draw.place_robot(self.scene, 0.0, 0.0, 0.0, visible=False)
                self.time_text.content = "Nothing to replay for this attempt."
            return
        x, y, theta = track.pose_at(track.t[0] + t)
        draw.place_robot(self.scene, x, y, theta)
        suffix = " (untimed path, paced at v_max)" if track.kind == "waypoints" else ""
        self.time_text.content = f"t = {t:.2f} s of {track.duration:.2f} s{suffix}"

    # --- live updates --------------------------------------------------------------------------------

    def apply(self, changes: Changes) -> None:
        """New plans, new attempts or a new status: refresh what this tab shows, keeping the user's picks."""
        if self.closed or not isinstance(self.access, (OpenAccess, KeyAccess)):
            return
        if changes.new_plans or changes.plan_ids:
            self.refresh_plans()
        with self._lock:
            plan_id = self.shown.plan_id
            if plan_id is None:
                if self._plans and self._follow_new_plans:
                    self.show_plan(None)
                return
            if plan_id in changes.plan_ids:
                plan = self._source.plan(plan_id)
                if plan is not None and self._may_see(plan):
                    self._load(plan, self._source.attempts(plan_id))

    # --- the ?plan=<id>&token=<token> link ----------------------------------------------------------

    def requested_link(self, timeout: float = 10.0) -> PageLink:
        """The `plan` and `token` query parameters of the tab's URL (viser does not pass them: a tiny
        script reports them).

        The script writes `<nonce>:<the query as a JSON object>` to the tab's localStorage; the nonce
        tells this tab's answer from one another tab left behind.
        """
        nonce = uuid.uuid4().hex
        script = (
            f"localStorage.setItem('viser-user:{_LINK_KEY}', '{nonce}:' + "
            "JSON.stringify(Object.fromEntries(new URLSearchParams(location.search))))"
        )
        probe = self.gui.add_html(f'<img src="data:," alt="" style="display:none" onerror="{script}">')
        deadline = time.monotonic() + timeout
        try:
            while time.monotonic() < deadline:
                try:
                    value = self.client.local_storage.get_item(_LINK_KEY, timeout=max(0.1, deadline - time.monotonic()))
                except (TimeoutError, RuntimeError):  # no answer, the tab closed, or no localStorage
                    return PageLink()
                if value and value.startswith(nonce + ":"):
                    return _page_link(value[len(nonce) + 1:])
                time.sleep(0.05)
            return PageLink()
        finally:
            if not self.closed:
                probe.remove()

    def close(self) -> None:
        with self._lock:
            self.closed = True
            self.playing = False


def _page_link(query_json: str) -> PageLink:
    try:
        query = json.loads(query_json)
    except ValueError:
        return PageLink()
    if not isinstance(query, dict):
        return PageLink()
    plan, token = query.get("plan"), query.get("token")
    return PageLink(plan if isinstance(plan, str) and plan else None, token if isinstance(token, str) and token else None)


def _same_track(a: Track, b: Track) -> bool:
    return a.kind == b.kind and a.xy.shape == b.xy.shape and bool((a.xy == b.xy).all()) and bool((a.t == b.t).all())

