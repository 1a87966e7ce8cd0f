from app.dialogue import HISTORY_TOKENS, estimate_tokens
from app.controller.prompting import RefusedController, controller_messages, extract_code

CODE = "import math\n\nclass Controller:\n    pass\n"


def test_extract_code_from_a_fenced_block_json_or_bare_code():
    assert extract_code(f"Sure!\n```python\n{CODE}```\nThis turns first.") == CODE
    assert extract_code(f"```Python\r\n{CODE}```") == CODE
    assert extract_code("```text\nnot code\n```\n```py\n" + CODE + "```") == CODE
    assert extract_code('{"code": "class Controller:\\n    pass"}') == "class Controller:\n    pass\n"
    assert extract_code(CODE) == CODE
    assert extract_code("```python\n" + CODE) == CODE  # a reply cut off before its closing fence
    assert extract_code("I would use a PID controller.") is None


def test_the_prompt_states_the_contract_limits_and_cases(library):
    system, user = controller_messages(library)
    assert "You write Python controllers" in system["content"]
    text = user["content"]
    assert "speed |v| <= 3 m/s, turn rate |w| <= 5 rad/s" in text
    assert "def control(self, state, t, waypoints):" in text
    assert "only `import math` is allowed" in text
    assert all(f"- {case.name}: " in text for case in library.cases)
    assert "refused" not in text



def test_extract_code_takes_the_last_class_block_after_the_reasoning():
    reply = (
        "Step 1: a first draft.\n```python\nclass Controller:\n    pass\n```\n"
        "Step 2: it ignores the deadlines; the final version:\n```python\nclass Controller:\n    final = True\n```"
    )
    assert extract_code(reply) == "class Controller:\n    final = True\n"


def test_a_controller_from_elsewhere_is_quoted_and_a_long_one_says_what_was_left_out(library):
    """The cache's or the reference's controller was never the model's reply: its code goes into the feedback."""
    elsewhere = RefusedController("Case zigzag: rho = -1", code="class Controller: pass")
    system, user = controller_messages(library, [elsewhere])
    assert user["content"].startswith(controller_messages(library)[1]["content"])
    assert "Your previous controller was refused.\n```python\nclass Controller: pass\n```\nWhy:\nCase zigzag: rho = -1" in (
        user["content"]
    )
    long_code = "class Controller:\n" + "    # a long comment line of the controller\n" * 400 + "    final = True"
    quoted = controller_messages(library, [RefusedController("Case zigzag: rho = -1", code=long_code)])[1]["content"]
    left_out = len(long_code) - 1500 - 6000
    assert f"\n[... {left_out} characters left out ...]\n" in quoted
    assert "class Controller:" in quoted and "    final = True\n```\nWhy:" in quoted


def test_a_refused_reply_comes_back_as_the_assistant_turn_and_old_ones_are_summarised(library):
    own = [RefusedController(f"Motional verification failed on {n} of 12 cases:\nCase zigzag", reply=f"try {n}") for n in (1, 2)]
    messages = controller_messages(library, own)
    assert [m["role"] for m in messages] == ["system", "user", "assistant", "user", "assistant", "user"]
    assert [messages[2]["content"], messages[4]["content"]] == ["try 1", "try 2"]
    assert messages[3]["content"].startswith("Your previous controller was refused.\nWhy:\nMotional verification failed on 1")
    assert "```python\n" not in messages[3]["content"]  # the code is in the reply, not quoted again

    replies = [RefusedController(f"Motional verification failed on {n} of 12 cases:", reply="x" * 8000) for n in range(5)]
    bounded = controller_messages(library, replies)
    assert [m["role"] for m in bounded][2:] == ["assistant", "user"] * 2  # what fits in HISTORY_TOKENS (3 chars a token)
    assert sum(estimate_tokens(m["content"]) for m in bounded[2:]) <= HISTORY_TOKENS
    assert bounded[1]["content"].endswith(
        "Your 3 earliest answers to this request were refused (summarised; the latest ones follow in full):\n"
        "- A refused controller: Motional verification failed on 0 of 12 cases:\n"
        "- A refused controller: Motional verification failed on 1 of 12 cases:\n"
        "- A refused controller: Motional verification failed on 2 of 12 cases:\n"
    )
