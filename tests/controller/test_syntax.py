import pytest

from app.controller import syntax_verification

GOOD = """
import math

class Controller:
    def __init__(self, v_max, w_max, dt):
        self.v_max = v_max

    def control(self, state, t, waypoints):
        return 0.0, math.sin(t)
"""


def test_syntax_verification_accepts_the_contract():
    assert syntax_verification(GOOD) == []


def test_syntax_error_reports_line_and_column(controller_code):
    issues = syntax_verification(controller_code("syntax_error"))
    assert [str(issue) for issue in issues] == ["line 13, column 25: SyntaxError: expected ':' in `if not waypoints`"]


def test_imports_other_than_math_are_refused_with_their_line():
    code = "import os\nfrom numpy import array\nimport ctypes, math\n" + GOOD
    assert [str(issue) for issue in syntax_verification(code)] == [
        "line 1: import of 'os' is not allowed (allowed: math)",
        "line 2: import from 'numpy' is not allowed (allowed: math)",
        "line 3: import of 'ctypes' is not allowed (allowed: math)",
    ]


def test_escape_hatches_are_refused_as_a_first_filter():
    code = GOOD + "\nx = ().__class__.__base__.__subclasses__()\ny = eval('1')\n"
    messages = [issue.message for issue in syntax_verification(code)]
    assert "access to the special attribute '__subclasses__' is not allowed" in messages
    assert "use of 'eval' is not allowed in a controller" in messages


def test_missing_class_and_wrong_signature_name_the_contract():
    assert [str(i) for i in syntax_verification("def control(state, t, waypoints):\n    return 0, 0\n")] == [
        "code: no top-level class named 'Controller'; define `class Controller:`"
    ]
    code = "class Controller:\n    def __init__(self, v_max, w_max, dt):\n        pass\n    def control(self, state):\n        return 0, 0\n"
    assert [str(i) for i in syntax_verification(code)] == [
        "line 4: `control` takes (self, state); the contract is `def control(self, state, t, waypoints)`"
    ]


# Issue 25 item 15: ways past the filter to sys.modules and the driver's ctypes (seccomp held each).
BYPASSES = {
    "loader_posix": ("__loader__.load_module('posix')", "use of '__loader__' is not allowed"),
    "loader_sys": ("__loader__.load_module('sys').modules", "use of '__loader__' is not allowed"),
    "loader_gc": ("__loader__.load_module('gc').get_objects()", "use of '__loader__' is not allowed"),
    "loader_signal": ("__loader__.load_module('_signal')", "use of '__loader__' is not allowed"),
    "loader_thread": ("__loader__.load_module('_thread')", "use of '__loader__' is not allowed"),
    "spec_loader": ("__spec__.loader.load_module('posix')", "use of '__spec__' is not allowed"),
    "format_walk": (
        "'{0.__func__.__globals__[__builtins__][open]}'.format(self.step)",
        "the format field {0.__func__.__globals__[__builtins__][open]} walks to a name starting with '_'",
    ),
    "format_map_walk": ("'{s.__class__}'.format_map({'s': self})", "the format field {s.__class__} walks"),
    "nested_spec_walk": ("'{0:{1.__class__}}'.format(1, self)", "the format field {1.__class__} walks"),
    "item_walk": ("'{0[_private]}'.format(self.table)", "the format field {0[_private]} walks"),
    "template_built_at_run_time": ("('{0.' + '__class__}').format(self)", "`.format` is allowed on a string literal only"),
    "unbound_format": ("str.format('{0}', self)", "`.format` is allowed on a string literal only"),
    "f_string_template": ("f'{{0.{t}}}'.format(self)", "`.format` is allowed on a string literal only"),
}


def controller_doing(expression: str) -> str:
    return f"""
import math

class Controller:
    def __init__(self, v_max, w_max, dt):
        self.table = {{}}

    def step(self):
        return 0.0

    def control(self, state, t, waypoints):
        leak = {expression}
        return 0.0, 0.0
"""


@pytest.mark.parametrize("name", sorted(BYPASSES))
def test_the_filter_refuses_the_loader_spec_and_format_string_bypasses(name):
    expression, message = BYPASSES[name]
    issues = syntax_verification(controller_doing(expression))
    assert issues and message in issues[0].message, issues
    assert issues[0].line == 12


@pytest.mark.parametrize(
    "expression", ["'{}: {:.2f}'.format(t, state[0])", "'{0.real}'.format(t)", "f'{t:.2f}'", "'%s' % t", "'{_}'.format(_=t)"]
)
def test_the_filter_still_accepts_ordinary_string_formatting(expression):
    assert syntax_verification(controller_doing(expression)) == []
