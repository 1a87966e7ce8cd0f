"""One backend vocabulary: the `Backend` enum is what requests, planners and error messages spell."""

import json
import typing

import pytest

from app.composition import make_planners
from app.contracts import PlanRefused
from app.domain import FALLBACKS, Backend, PlanRequest


def test_requests_take_the_wire_names_and_give_them_back():
    request = PlanRequest.model_validate_json('{"scenario": "household", "stl": "true", "backend": "translate+solver"}')
    assert request.backend is Backend.TRANSLATE_SOLVER
    assert json.loads(request.model_dump_json())["backend"] == "translate+solver"
    assert json.dumps(request.model_dump(include={"backend"})) == '{"backend": "translate+solver"}'
    schema = PlanRequest.model_json_schema()
    assert schema["$defs"]["Backend"]["enum"] == ["llm", "solver", "translate+solver"]


def test_the_request_fallback_field_admits_exactly_the_fallback_backends():
    fallback = PlanRequest.model_fields["fallback"].annotation
    literal = next(arg for arg in typing.get_args(fallback) if arg is not type(None))
    assert list(typing.get_args(literal)) == list(FALLBACKS)


@pytest.mark.parametrize("backend", list(Backend))
def test_each_backend_names_its_planners(backend):
    planners = make_planners(backend.value)
    assert planners.name is backend
    assert (planners.translator is None) == (backend is Backend.SOLVER)


def test_an_unknown_backend_or_fallback_is_refused_in_the_enums_words():
    with pytest.raises(PlanRefused, match=r"^unknown backend 'gpt'; the backends are llm, solver, translate\+solver$"):
        make_planners("gpt")
    with pytest.raises(PlanRefused, match=r"^unknown fallback 'llm'; the fallbacks are solver$"):
        make_planners(Backend.LLM, fallback="llm")
