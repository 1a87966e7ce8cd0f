"""The trajectory stage: LLM-written controllers, our unicycle simulator, a sandbox, a case library.

    stage = ControllerStage(cache=FileControllerCache())          # the cascade's TrajectoryStage
    report = motional_verification(code, load_case_library(scenario.robot, scenario=scenario))
    report.passed, report.cases, report.feedback()

Modules: `unicycle` (the model, standard library only), `simulation` (controls -> clipped, flagged
trajectory), `sandbox` (the isolated child process and its driver `_driver.py`), `syntax` (the contract
check), `cases` (the case format, pinned case files, choosing a library), `case_generator` (the cases
generated for any robot's limits and map), `verification`, `cache`, `prompting`,
and `stage`; the unicycle model and the reference controller are in `app.robot`.

Kinematic constraints: the trajectory always comes from our simulator with the controls clipped to
v_max / w_max, so it is feasible by construction; requests beyond the limits are reported as
`KinematicFlags` (informative, see `stage`), and a plan's verdict is rho >= 0 of that trajectory.

Errors: `SandboxUnavailable` (the requested isolation cannot be provided here), `CaseLibraryError`
(a case file is invalid, or a robot's generated cases would exceed the library's bounds). A controller that fails is a verdict, not an error.
"""

from app.contracts import CachedController, ControllerCache
from app.controller.cache import FileControllerCache, default_cache_dir, robot_model_key
from app.controller.case_generator import MAX_LIBRARY_STEPS, CaseMap, generate_case_library, load_case_library
from app.controller.cases import (
    BUNDLED_CASES_FOLDER,
    COVERAGE,
    CaseLibrary,
    CaseLibraryError,
    CaseRegion,
    ControllerCase,
    list_case_libraries,
    load_case_file,
)
from app.controller.sandbox import (
    CaseRun,
    ControllerError,
    SandboxCase,
    SandboxRun,
    SandboxSettings,
    SandboxUnavailable,
    bubblewrap_available,
    run_in_sandbox,
)
from app.controller.simulation import simulate
from app.controller.stage import ControllerStage
from app.controller.syntax import ALLOWED_IMPORTS, SyntaxIssue, syntax_verification
from app.controller.verification import (
    CaseVerdict,
    MotionalReport,
    TrajectoryCheck,
    case_formula,
    drive_plan,
    motional_verification,
)
from app.domain import KinematicFlags

__all__ = [
    "ALLOWED_IMPORTS",
    "BUNDLED_CASES_FOLDER",
    "COVERAGE",
    "CachedController",
    "CaseLibrary",
    "CaseLibraryError",
    "CaseMap",
    "CaseRegion",
    "CaseRun",
    "CaseVerdict",
    "ControllerCache",
    "ControllerCase",
    "ControllerError",
    "ControllerStage",
    "FileControllerCache",
    "KinematicFlags",
    "MAX_LIBRARY_STEPS",
    "MotionalReport",
    "SandboxCase",
    "SandboxRun",
    "SandboxSettings",
    "SandboxUnavailable",
    "SyntaxIssue",
    "TrajectoryCheck",
    "bubblewrap_available",
    "case_formula",
    "default_cache_dir",
    "drive_plan",
    "generate_case_library",
    "list_case_libraries",
    "load_case_file",
    "load_case_library",
    "motional_verification",
    "robot_model_key",
    "run_in_sandbox",
    "simulate",
    "syntax_verification",
]
