from app.controller.prompting import controller_messages, extract_code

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

    refused = controller_messages(library, ("class Controller: pass", "Case zigzag: rho = -1"))[1]["content"]
    assert "Your previous controller was refused:\n```python\nclass Controller: pass\n```\nCase zigzag: rho = -1" in refused


def test_extract_code_takes_the_last_class_block_after_the_reasoning():
    reply = (
        "Step 1: a first draft.\n```python\nclass Controller:\n    pass\n```\n"
        "Step 2: it ignores the deadlines; the final version:\n```python\nclass Controller:\n    final = True\n```"
    )
    assert extract_code(reply) == "class Controller:\n    final = True\n"
