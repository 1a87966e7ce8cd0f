"""One LLM client per worker process: the cascade's runner shares it (and what it learned about an
endpoint) by every plan it runs, and the worker closes it when it stops."""

import pytest

from app.composition import Configuration, cascade_runner
from app.core.config import Settings
from app.domain import PlanRequest
from app.llm import LlmSettings
from app.llm.testing import ENGINES, ScriptedLlmServer
from app.robot import reference_code
from app.storage import FINAL_STATUSES
from tests.storage.databases import add_plans, database_url, db  # fixtures
from tests.utils.stage_scripts import StageScript, times_reply, waypoints_reply
from tests.utils.workers import FAST, finished_plans, run_worker
from workers import Worker

SPEC = "eventually[0,10](in(LivingRoom)) and eventually[0,20](in(Kitchen)) and always(not in(Bedroom))"


@pytest.mark.timeout(120)
def test_plans_of_one_worker_share_what_the_client_learned_about_the_endpoint(db, database_url):
    script = StageScript(
        task=[waypoints_reply((3.5, 4.5), (0.5, 1.0))], time=[times_reply(3.0, 7.0)],
        controller=[f"```python\n{reference_code()}\n```"],
    )
    first, second = add_plans(db, [PlanRequest(scenario="household", stl=SPEC, backend="llm")] * 2)
    settings = Settings(database_url=database_url, **FAST)
    with ScriptedLlmServer(responder=script, engine=ENGINES["openai-reasoning"]) as server:
        llm = LlmSettings(base_url=server.base_url, model="o-scripted", api_key=None, max_retries=1)
        runner = cascade_runner(Configuration.of(settings, llm), db)
        worker = Worker(db, settings, runner, concurrency=1)
        run_worker(worker, lambda: all(plan.status in FINAL_STATUSES for plan in finished_plans(db).values()), timeout=90)

    plans = finished_plans(db)
    assert plans[first].status == plans[second].status == "succeeded", (plans[first].reason, plans[second].reason)
    refused = [body for body in server.requests if {"max_tokens", "temperature", "top_p"} & body.keys()]
    assert len(refused) == 3, "max_tokens, temperature and top_p are each refused once, by the first plan only"
    assert server.requests.index(refused[-1]) == 2
    # The first plan: three refused calls, then task, time and controller; the second: task and time only
    # (its controller is the cached one), none refused.
    assert (plans[first].llm_calls, plans[second].llm_calls) == (6, 2)
    assert len({peer for peer in server.peers}) == 1, "one keep-alive connection served both plans"
    assert runner._llm_client is None  # closed and dropped when the worker stopped
