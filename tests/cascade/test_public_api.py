"""The names other packages import from app.cascade, app.contracts, app.dialogue, app.verification and
app.composition (a change here is a contract change)."""

import app.cascade as cascade
import app.composition as composition
import app.contracts as contracts
import app.dialogue as dialogue
import app.verification as verification


def test_cascade_exports_exactly_its_contract():
    assert sorted(cascade.__all__) == ["LlmTaskPlanner", "LlmTimePlanner", "LlmTranslator", "run_plan"]
    assert all(hasattr(cascade, name) for name in cascade.__all__)


def test_contracts_export_the_stage_contracts():
    assert sorted(contracts.__all__) == sorted([
        "AttemptRecorder", "BudgetExhausted", "CachedController", "ControllerCache", "Feedback", "FeedbackStage",
        "MemorySink", "PlanContext", "PlanRefused", "Planners", "Proposal", "TaskPlanner", "TimePlanner",
        "TrajectoryResult", "TrajectoryStage", "Translator",
    ])
    assert all(hasattr(contracts, name) for name in contracts.__all__)


def test_the_dialogue_exports_the_conversation_and_the_budgeted_request():
    assert sorted(dialogue.__all__) == [
        "HISTORY_TOKENS", "StageReply", "Turn", "conversation", "estimate_tokens", "first_line", "quoted_reply",
        "request_within_budget",
    ]
    assert all(hasattr(dialogue, name) for name in dialogue.__all__)


def test_verification_and_composition_names_all_exist():
    for package in (verification, composition):
        assert all(hasattr(package, name) for name in package.__all__), package.__name__
    assert {"logical_verification", "temporal_verification", "trajectory_verification", "path_signal",
            "timed_path_signal", "trajectory_signal"} <= set(verification.__all__)
    assert {"choose_backend", "planners_for", "load_configuration", "cascade_runner", "api_app"} <= set(composition.__all__)
