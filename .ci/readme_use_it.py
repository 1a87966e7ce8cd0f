"""The README's first hour, verbatim: a fresh clone, its set-up command, then its "Use it" commands.

Run by `.ci/run` after the test suite (with the test venv's Python). In a fresh clone of HEAD it runs the
README's first set-up command as written (a new venv, the install, `t3 serve`), then every command of
the "Use it" code block, the `t3 plan` and `t3 scenarios` commands its prose names, and the
"Point it at an LLM" block against a scripted OpenAI-compatible server listening where that block points.
Only the README's placeholders are filled in: `<id>` (the id the POST answered), `'...'` (the formula of
that POST), `<name>` and `[--json]`. Exit 0 when every command did what the README says; otherwise the
first failing command, its output and the service's log.
"""

import json
import os
import re
import shlex
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

from app.llm.testing import ScriptedLlmServer, ScriptedReply

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
INSTALL_AND_START_S = 600  # a cold pip install on a 2-core CI machine
PLAN_S = 120


class ReadmeStepFailed(Exception):
    pass


def section(title: str) -> str:
    start = README.index(f"{title}\n")
    following = re.search(r"^##+ ", README[start + len(title):], flags=re.MULTILINE)
    return README[start:start + len(title) + (following.start() if following else len(README))]


def bash_blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, flags=re.DOTALL)


def commands(block: str) -> list[str]:
    """The block's commands: continuation lines joined, each line one command (comments kept: bash drops them)."""
    return [line.strip() for line in block.replace("\\\n", " ").splitlines() if line.strip()]


def run(command: str, cwd: Path, env: dict[str, str], *, timeout: float = 120) -> str:
    print(f"$ {command}", flush=True)
    # `source .venv/bin/activate` is what the README tells a new user to do once per shell
    done = subprocess.run(
        ["bash", "-c", f"source .venv/bin/activate && {command}"], cwd=cwd, env=env,
        capture_output=True, text=True, timeout=timeout,
    )
    if done.returncode != 0:
        raise ReadmeStepFailed(f"`{command}` exited {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return done.stdout


def wait_for(url: str, timeout: float, service: subprocess.Popen) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if service.poll() is not None:
            raise ReadmeStepFailed(f"the set-up command exited {service.returncode} before {url} answered")
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                if response.status == 200:
                    return
        except (urllib.error.URLError, ConnectionError, TimeoutError):
            pass
        time.sleep(1)
    raise ReadmeStepFailed(f"{url} did not answer within {timeout:.0f} s of the set-up command")


def check(condition: bool, what: str) -> None:
    if not condition:
        raise ReadmeStepFailed(what)


def use_it(clone: Path, env: dict[str, str]) -> None:
    post, *rest = commands(bash_blocks(section("## Use it"))[0])
    created = json.loads(run(post, clone, env))
    plan_id, formula = created["id"], re.search(r'"stl": "([^"]+)"', post).group(1)
    check(created["status"] in ("queued", "running", "succeeded"), f"the POST answered {created}")

    deadline = time.monotonic() + PLAN_S
    while (plan := json.loads(run(rest[0].replace("<id>", plan_id), clone, env)))["status"] in ("queued", "running"):
        check(time.monotonic() < deadline, f"plan {plan_id} still {plan['status']} after {PLAN_S} s")
        time.sleep(1)
    check(plan["status"] == "succeeded" and plan["rho"] >= 0, f"the README's plan did not succeed: {plan}")
    check(bool(plan["trajectory"]) and plan["viewer_url"], f"no trajectory or viewer link: {plan}")
    attempts = json.loads(run(rest[1].replace("<id>", plan_id), clone, env))
    check(len(attempts["data"]) >= 1 and attempts["count"] >= 1, f"no attempts listed: {attempts}")
    events = run(rest[2].replace("<id>", plan_id), clone, env, timeout=30)
    check("event: finished" in events, f"the event stream did not end with `finished`:\n{events}")
    with urllib.request.urlopen(plan["viewer_url"], timeout=10) as page:  # "replay it": the page is served
        check(page.status == 200, f"the replay page answered {page.status}")

    prose = section("## Use it")
    (one_process,) = re.findall(r"`(t3 plan [^`]+)`", prose)
    planned = json.loads(run(one_process.replace("'...'", shlex.quote(formula)).replace("[--json]", "--json"), clone, env))
    check(planned["status"] == "succeeded", f"`t3 plan` did not succeed: {planned}")
    (listing,) = re.findall(r"`(t3 scenarios <name>)`", prose)
    check("Kitchen" in run(listing.replace("<name>", "household"), clone, env), "t3 scenarios household lists no Kitchen")


def point_it_at_an_llm(clone: Path, env: dict[str, str]) -> None:
    block = commands(bash_blocks(section("### Point it at an LLM"))[0])
    port = int(re.search(r"T3_LLM_BASE_URL=http://127\.0\.0\.1:(\d+)/v1", block[0]).group(1))
    with ScriptedLlmServer([ScriptedReply(content='{"ok": true}')], port=port) as server:
        shown_and_checked = run("\n".join(block), clone, env)
    shown = json.loads(shown_and_checked[:shown_and_checked.rindex("}") + 1])
    check(set(shown) == {"translation", "task", "time", "controller"}, f"t3 llm show printed {shown}")
    check("sandbox" in shown["controller"], "t3 llm show does not report the controller sandbox")
    checked = shown_and_checked[shown_and_checked.rindex("}") + 1:].splitlines()  # `run` already required exit 0
    check(any(line.startswith("ok ") for line in checked), f"t3 llm check did not pass:\n{shown_and_checked}")
    check(len(server.requests) == 1, f"t3 llm check sent {len(server.requests)} requests, not one per endpoint")


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="t3-readme-") as folder:
        clone = Path(folder) / "t3"
        subprocess.run(["git", "clone", "--quiet", str(REPO), str(clone)], check=True)
        env = {key: value for key, value in os.environ.items() if not key.startswith(("T3_", "VIRTUAL_ENV"))}
        env.pop("DATABASE_URL", None)
        set_up = bash_blocks(section("## Set-up"))[0].strip()
        print(f"$ {set_up}", flush=True)
        log_path = Path(folder) / "serve.log"
        with open(log_path, "w") as log:
            service = subprocess.Popen(["bash", "-c", set_up], cwd=clone, env=env, stdout=log, stderr=subprocess.STDOUT,
                                       start_new_session=True)
        try:
            wait_for("http://127.0.0.1:8000/readyz", INSTALL_AND_START_S, service)
            use_it(clone, env)
            point_it_at_an_llm(clone, env)
        except (ReadmeStepFailed, subprocess.TimeoutExpired) as failure:
            print(f"README path failed: {failure}\n--- t3 serve log (tail)\n{log_path.read_text()[-4000:]}", file=sys.stderr)
            return 1
        finally:
            if service.poll() is None:
                os.killpg(service.pid, signal.SIGTERM)
                service.wait(60)
        print("README path ok: set-up, Use it and Point it at an LLM ran as written")
        return 0


if __name__ == "__main__":
    sys.exit(main())
