"""`ViewerServer`: viser's own HTTP + websocket server (a background thread), one `ReplaySession` per tab.

viser is not an ASGI app: it runs beside the API on its own port. If the port is taken viser quietly
takes the next one, so `.port` is read back after the start (port 0 picks a free one).
Two threads of ours: the poller asks the `PlanSource` for changes every `poll_seconds` and hands them
to every session (new attempts appear without a reload), counting its rounds in `poll_generation`;
the player advances the playing sessions (and nudges freshly drawn labels, `ReplaySession.nudge_labels_if_due`).

A plan's map comes from `scenario_for(plan)`, the one place the viewer resolves it.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

from viser import ClientHandle, ViserServer

from app.scenarios import Scenario, ScenarioError
from app.viewer.access import decide_access
from app.viewer.scene import camera_for
from app.viewer.session import ReplaySession
from app.viewer.source import PlanRecord, PlanSource

log = logging.getLogger(__name__)

_PLAYER_HZ = 20.0


class ViewerServer:
    """The replay page. `start()` binds and returns at once; `stop()` closes it and its threads."""

    def __init__(
        self, source: PlanSource, host: str = "127.0.0.1", port: int = 0, *, poll_seconds: float = 1.0,
        scenarios_folder: Path | str | None = None, token_secret: str | None = None, require_keys: bool = False,
    ) -> None:
        self.source = source
        self.token_secret = token_secret  # checks the token in a plan's viewer_url (`app.viewer.access`)
        self.require_keys = require_keys
        self.host = host
        self.requested_port = port
        self.poll_seconds = poll_seconds
        self._server: ViserServer | None = None
        self._sessions: dict[int, ReplaySession] = {}
        self._sessions_lock = threading.Lock()
        self._stopping = threading.Event()
        self._threads: list[threading.Thread] = []
        self._polled = threading.Condition()
        self.poll_generation = 0  # poll rounds done (tests wait for rounds instead of sleeping)
        self._scenarios_folder = scenarios_folder

    # --- lifecycle -----------------------------------------------------------------------------------

    def start(self) -> "ViewerServer":
        if self._server is not None:
            return self
        server = ViserServer(host=self.host, port=self.requested_port, label="T3 replay", verbose=False)
        server.gui.configure_theme(show_share_button=False, show_logo=False, control_width="large")
        server.scene.set_up_direction("+z")
        server.scene.world_axes.visible = False
        server.scene.configure_default_lights(cast_shadow=False)  # a flat map needs none; software WebGL is slow
        # No environment map either: its first render took 15 s in software WebGL; an ambient light
        # keeps the flat colours bright instead.
        server.scene.configure_environment_map(None)
        server.scene.add_light_ambient("/lights/ambient", intensity=1.2)
        self._aim_initial_camera(server)
        server.on_client_connect(self._connect)
        server.on_client_disconnect(self._disconnect)
        self._server = server
        self._stopping.clear()
        self._threads = [
            threading.Thread(target=self._poll_loop, name="t3-viewer-poll", daemon=True),
            threading.Thread(target=self._player_loop, name="t3-viewer-player", daemon=True),
        ]
        for thread in self._threads:
            thread.start()
        log.info("replay page at %s", self.url)
        return self

    def stop(self) -> None:
        self._stopping.set()
        for thread in self._threads:
            thread.join(timeout=5)
        self._threads = []
        if self._server is not None:
            self._server.stop()
            self._server = None
        with self._sessions_lock:
            self._sessions.clear()

    def __enter__(self) -> "ViewerServer":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    @property
    def viser(self) -> ViserServer:
        if self._server is None:
            raise RuntimeError("the viewer is not started")
        return self._server

    @property
    def port(self) -> int:
        return self.viser.get_port()

    @property
    def url(self) -> str:
        host = self.host if self.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
        return f"http://{host}:{self.port}/"

    def plan_url(self, plan_id: str) -> str:
        return f"{self.url}?plan={plan_id}"

    # --- sessions ------------------------------------------------------------------------------------

    def sessions(self) -> list[ReplaySession]:
        with self._sessions_lock:
            return list(self._sessions.values())

    def wait_for_session(self, timeout: float = 10.0) -> ReplaySession:
        """The first tab's session once it has drawn its first content (for tests and scripts driving a
        browser: a plan shown before that would be replaced by the tab's own first plan)."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            sessions = self.sessions()
            if sessions and sessions[0].opened.wait(max(0.0, deadline - time.monotonic())):
                return sessions[0]
            time.sleep(0.05)
        raise TimeoutError(f"no browser connected to {self.url} within {timeout} s")

    def wait_for_polls(self, rounds: int = 2, timeout: float = 10.0) -> None:
        """Return once the poller has finished `rounds` more rounds (each round delivers what changed)."""
        with self._polled:
            target = self.poll_generation + rounds
            if not self._polled.wait_for(lambda: self.poll_generation >= target, timeout):
                raise TimeoutError(f"the viewer polled {self.poll_generation} times, not {target}, in {timeout} s")

    def scenario_for(self, plan: PlanRecord) -> Scenario:
        """The map `plan` was planned on, never a later edit: the version of a user's map it recorded, or the
        built-in of its name. The one place the page resolves a plan's scenario. Raises `ScenarioError`."""
        scenario = self.source.scenario_of(plan.id, self._scenarios_folder)
        if scenario is None:
            raise ScenarioError(f"plan {plan.id} is no longer stored, so neither is its map")
        return scenario

    def _aim_initial_camera(self, server: ViserServer) -> None:
        # What a new tab's camera starts from before its session aims it at its plan's map.
        newest = self.source.recent_plans(1)
        if not newest:
            return  # viser's default camera; the first plan's map aims it
        plan = self.source.plan(newest[0].id)
        try:
            scenario = self.scenario_for(plan) if plan is not None else None
        except Exception:  # an unknown scenario: leave viser's default camera
            return
        if scenario is None:
            return
        position, look_at = camera_for(scenario, width_px=1280, height_px=800)
        server.initial_camera.position = position
        server.initial_camera.look_at = look_at
        server.initial_camera.up = (0.0, 0.0, 1.0)

    def _connect(self, client: ClientHandle) -> None:
        try:
            self._open_session(client)
        except Exception:  # viser's thread pool would swallow it
            log.exception("replay page: could not open a session for client %s", client.client_id)

    def _open_session(self, client: ClientHandle) -> None:
        session = ReplaySession(client, self.source, self.scenario_for)  # it says "loading" until `open`
        with self._sessions_lock:
            self._sessions[client.client_id] = session
        # the link first: drawing the newest plan before knowing it would show a link the wrong plan
        link = session.requested_link()
        session.open(decide_access(
            link, active_keys=self.source.active_api_keys(), secret=self.token_secret, require_keys=self.require_keys,
        ))

    def _disconnect(self, client: ClientHandle) -> None:
        with self._sessions_lock:
            session = self._sessions.pop(client.client_id, None)
        if session is not None:
            session.close()

    # --- threads -------------------------------------------------------------------------------------

    def _poll_loop(self) -> None:
        cursor = None
        while not self._stopping.is_set():
            try:
                changes = self.source.changes(cursor)
                if cursor is not None and changes:
                    for session in self.sessions():
                        session.apply(changes)
                cursor = changes.cursor
            except Exception:  # a database hiccup must not end live updates; try again next round
                log.exception("replay page: polling for plan changes failed")
            with self._polled:
                self.poll_generation += 1
                self._polled.notify_all()
            self._stopping.wait(self.poll_seconds)

    def _player_loop(self) -> None:
        while not self._stopping.wait(1.0 / _PLAYER_HZ):
            for session in self.sessions():
                try:
                    session.nudge_labels_if_due()
                    if session.playing:
                        session.advance()
                except Exception:
                    log.exception("replay page: advancing the replay failed")
