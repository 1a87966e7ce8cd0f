"""The stage contracts, below the cascade and the stages: protocols, proposals, feedback, results, attempt recording.

    context: PlanContext                          # what a stage may read about its plan
    proposal = await planner.plan_waypoints(context, feedback)     # a TaskPlanner proposes ...
    await context.sink.record(attempt)            # ... the cascade verifies and records

Errors: `PlanRefused` (the request cannot run as asked; raised before any work) and `BudgetExhausted`
(a stage must stop: the plan's LLM call budget is spent). A refused proposal is feedback, not an error.
"""

from app.contracts.attempts import AttemptRecorder, MemorySink
from app.contracts.controllers import CachedController, ControllerCache
from app.contracts.stages import (
    BudgetExhausted,
    Feedback,
    FeedbackStage,
    PlanContext,
    PlanRefused,
    Planners,
    Proposal,
    TaskPlanner,
    TimePlanner,
    TrajectoryResult,
    TrajectoryStage,
    Translator,
)

__all__ = [
    "AttemptRecorder",
    "BudgetExhausted",
    "CachedController",
    "ControllerCache",
    "Feedback",
    "FeedbackStage",
    "MemorySink",
    "PlanContext",
    "PlanRefused",
    "Planners",
    "Proposal",
    "TaskPlanner",
    "TimePlanner",
    "TrajectoryResult",
    "TrajectoryStage",
    "Translator",
]
