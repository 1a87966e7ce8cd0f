"""A stage's dialogue with its model, for every LLM stage (the cascade's planners and the controller).

    messages = conversation(system, first_user, turns)           # the retries so far, bounded in tokens
    asked = await request_within_budget(context, "task", messages, TaskAnswer)
    asked.reply or asked.error                                    # the reply, or why the provider failed

`request_within_budget` raises `BudgetExhausted` when the plan has no LLM call left and `PlanRefused`
(`llm-not-configured`) when the process has no LLM.
"""

from app.dialogue.conversation import HISTORY_TOKENS, Turn, conversation, estimate_tokens, first_line, quoted_reply
from app.dialogue.requests import StageReply, request_within_budget

__all__ = [
    "HISTORY_TOKENS",
    "StageReply",
    "Turn",
    "conversation",
    "estimate_tokens",
    "first_line",
    "quoted_reply",
    "request_within_budget",
]
