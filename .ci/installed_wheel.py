"""The built wheel, installed non-editable into a fresh venv outside the checkout, plans, serves and verifies.

Run by `.ci/run` after the suite (with the test venv's Python). It builds the wheel of HEAD's tree, installs
it into a new venv in a temporary folder, and from an empty working folder there runs `t3 serve` (its
migrations, API and worker) with one plan over HTTP, one `t3 plan` and one `t3 verify` of that plan's
trajectory. Nothing of the checkout is on the path: prompts, scenarios and migrations must come from the
installed package. Exit 0 when all three did what they should; otherwise the failing step and its output.
"""

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FORMULA = "eventually[0,10](in(Kitchen)) and eventually[0,25](in(Bedroom)) and always(not in(LivingRoom))"
INSTALL_S = 600
PLAN_S = 120


class StepFailed(Exception):
    pass


def run(command: list[str], cwd: Path, env: dict[str, str], *, timeout: float = 300, ok: tuple[int, ...] = (0,)) -> str:
    print(f"$ {' '.join(command)}", flush=True)
    done = subprocess.run(command, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    if done.returncode not in ok:
        raise StepFailed(f"{command} exited {done.returncode}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
    return done.stdout


def http_json(url: str, body: dict | None = None) -> dict:
    data = json.dumps(body).encode() if body is not None else None
    request = urllib.request.Request(url, data=data, headers={"content-type": "application/json"})
    with urllib.request.urlopen(request, timeout=10) as response:
        return json.loads(response.read())


def serve_one_plan(t3: str, work: Path, env: dict[str, str]) -> None:
    log_path = work / "serve.log"
    with open(log_path, "w") as log:
        service = subprocess.Popen([t3, "serve", "--port", "8170", "--viewer-port", "8171"], cwd=work, env=env,
                                   stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while True:
            if service.poll() is not None:
                raise StepFailed(f"t3 serve exited {service.returncode}:\n{log_path.read_text()[-3000:]}")
            try:
                http_json("http://127.0.0.1:8170/readyz")
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise StepFailed(f"t3 serve not ready in 120 s:\n{log_path.read_text()[-3000:]}") from None
                time.sleep(0.5)
        plan = http_json("http://127.0.0.1:8170/plans", {"scenario": "household", "stl": FORMULA})
        deadline = time.monotonic() + PLAN_S
        while plan["status"] in ("queued", "running"):
            if time.monotonic() > deadline:
                raise StepFailed(f"the served plan is still {plan['status']} after {PLAN_S} s")
            time.sleep(0.5)
            plan = http_json(f"http://127.0.0.1:8170/plans/{plan['id']}")
        if plan["status"] != "succeeded" or plan["rho"] < 0:
            raise StepFailed(f"the served plan did not succeed: {plan}\n{log_path.read_text()[-3000:]}")
        print(f"served plan {plan['id']}: succeeded, rho {plan['rho']:.3f}", flush=True)
    finally:
        if service.poll() is None:
            os.killpg(service.pid, signal.SIGTERM)
            service.wait(60)


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="t3-wheel-") as folder:
        root = Path(folder)
        dist, venv, work = root / "dist", root / "venv", root / "work"
        work.mkdir()
        env = {key: value for key, value in os.environ.items()
               if not key.startswith(("T3_", "VIRTUAL_ENV", "PYTHON")) and key != "DATABASE_URL"}
        env["T3_DATA_DIR"] = str(work / "data")
        try:
            run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(REPO)], root, env,
                timeout=INSTALL_S)
            (wheel,) = dist.glob("t3_planner-*.whl")
            run([sys.executable, "-m", "venv", str(venv)], root, env)
            run([str(venv / "bin" / "pip"), "install", "-q", str(wheel)], root, env, timeout=INSTALL_S)
            t3 = str(venv / "bin" / "t3")
            located = run([str(venv / "bin" / "python"), "-c", "import app; print(app.__file__)"], work, env).strip()
            if Path(located).resolve().is_relative_to(REPO.resolve()):
                raise StepFailed(f"the installed t3 imports the checkout ({located}), not the wheel")

            serve_one_plan(t3, work, env)
            planned = json.loads(run([t3, "plan", "--scenario", "household", "--stl", FORMULA, "--json"], work, env))
            if planned["status"] != "succeeded":
                raise StepFailed(f"`t3 plan` did not succeed: {planned}")
            trajectory = work / "trajectory.json"
            trajectory.write_text(json.dumps([[s["x"], s["y"], s["t"]] for s in planned["trajectory"]]))
            verdict = json.loads(run([t3, "verify", "--stl", FORMULA, "--trajectory", str(trajectory),
                                      "--scenario", "household", "--json"], work, env))
            if verdict["rho"] < 0:
                raise StepFailed(f"`t3 verify` refused the plan's own trajectory: {verdict}")
        except (StepFailed, subprocess.TimeoutExpired) as failure:
            print(f"installed wheel failed: {failure}", file=sys.stderr)
            return 1
        print(f"installed wheel ok: t3 serve planned, t3 plan succeeded, t3 verify rho {verdict['rho']:.3f}")
        return 0


if __name__ == "__main__":
    sys.exit(main())
