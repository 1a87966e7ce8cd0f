"""Every httpx2 exception is mapped at the seam; API keys never leak; the public names are stable."""

import inspect
import json
import logging
import traceback

import httpx2
import pytest

import app.llm
from app.llm import LlmClient, LlmConfigError, LlmError, LlmRequestError, LlmUnavailable, redact
from app.llm.testing import ScriptedLlmServer, ScriptedReply
from app.llm._errors import REDACTED
from tests.utils.scripted_llm import fast_settings

KEY = "sk-test-SECRET-0123456789abcdef"
MESSAGES = [{"role": "user", "content": "Go to A."}]


def _httpx_exception_classes() -> list[type[Exception]]:
    return sorted(
        (
            obj
            for obj in vars(httpx2).values()
            if inspect.isclass(obj) and issubclass(obj, Exception) and not issubclass(obj, Warning)
        ),
        key=lambda cls: cls.__name__,
    )


def _instance(cls: type[Exception]) -> Exception:
    request = httpx2.Request("POST", "http://llm.test/v1/chat/completions")
    if issubclass(cls, httpx2.HTTPStatusError):
        return cls("boom", request=request, response=httpx2.Response(418, request=request))
    if issubclass(cls, httpx2.RequestError):
        return cls("boom", request=request)
    try:
        return cls("boom")
    except TypeError:
        return cls()


def _expected(cls: type[Exception]) -> type[LlmError]:
    if issubclass(cls, (httpx2.UnsupportedProtocol, httpx2.InvalidURL)):
        return LlmConfigError
    if issubclass(cls, (httpx2.TransportError, httpx2.DecodingError)):
        return LlmUnavailable
    return LlmRequestError


def test_every_httpx2_exception_class_is_seen():
    names = {cls.__name__ for cls in _httpx_exception_classes()}
    assert {"HTTPError", "ReadTimeout", "ConnectError", "InvalidURL", "StreamConsumed", "CookieConflict"} <= names
    assert len(names) >= 25


@pytest.mark.anyio
@pytest.mark.parametrize("cls", _httpx_exception_classes(), ids=lambda cls: cls.__name__)
async def test_request_maps_every_httpx2_exception(cls):
    raised = _instance(cls)

    def handler(request: httpx2.Request) -> httpx2.Response:
        raise raised

    async with httpx2.AsyncClient(transport=httpx2.MockTransport(handler)) as http:
        llm = LlmClient(http)
        with pytest.raises(LlmError) as caught:
            await llm.request(MESSAGES, fast_settings("http://llm.test/v1", max_retries=1, api_key=KEY))

    assert type(caught.value) is _expected(cls)
    assert caught.value.__cause__ is raised
    assert cls.__name__ in str(caught.value)


def test_redact_literal_key_prefix_and_key_shapes():
    assert redact(f"bad key {KEY}!", [KEY]) == f"bad key {REDACTED}!"
    assert redact("Incorrect API key provided: sk-test-S***********cdef.", [KEY]) == (
        f"Incorrect API key provided: {REDACTED}."
    )
    assert redact("sent Authorization: Bearer abc.def-123", []) == f"sent Authorization: Bearer {REDACTED}"
    assert redact("key sk-proj-abcdef123 rejected", []) == f"key {REDACTED} rejected"
    assert redact("token gh_****wxyz invalid", []) == f"token {REDACTED} invalid"
    assert redact("an abc, a sk, plain text", ["abc", None, ""]) == "an abc, a sk, plain text"


@pytest.mark.anyio
async def test_api_key_never_leaks(caplog):
    caplog.set_level(logging.DEBUG)
    script = [
        ScriptedReply(status=500, content=f"internal error for key {KEY}"),
        ScriptedReply(content='{"a": 1}'),
        ScriptedReply(status=503, content=f"overloaded ({KEY[:12]}***{KEY[-4:]})"),
        ScriptedReply(status=401, content=f"Incorrect API key provided: {KEY}"),
    ]
    async with ScriptedLlmServer(script) as server, LlmClient() as llm:
        settings = fast_settings(server, api_key=KEY, max_retries=1)
        reply = await llm.request(MESSAGES, settings)  # 500 (key echoed), then success
        with pytest.raises(LlmRequestError) as caught:  # 503 (key half masked), then 401 (key echoed)
            await llm.request(MESSAGES, settings)
    errors: list[LlmError] = [caught.value]

    assert server.headers[0]["authorization"] == f"Bearer {KEY}"  # the key was sent, so it could leak
    assert len(caught.value.calls) == 2
    texts = [reply.model_dump_json(), caplog.text, repr(settings), settings.model_dump_json()]
    texts += [record.getMessage() for record in caplog.records]
    for error in errors:
        texts += [str(error), repr(error), "".join(traceback.format_exception(error))]
        texts += [call.model_dump_json() for call in error.calls]
    texts += [call.model_dump_json() for call in reply.calls]
    assert any("internal error for key" in text for text in texts)  # the echo itself was recorded, redacted
    for text in texts:
        assert KEY not in text and KEY[:12] not in text


def test_public_names_are_stable():
    assert sorted(app.llm.__all__) == [
        "LlmClient", "LlmConfigError", "LlmError", "LlmReply", "LlmRequestError", "LlmSettings", "LlmStage",
        "LlmUnavailable", "ModelSettings", "ReplyProgress",
        "StageOverrides", "StructuredOutputMode", "locate_answer", "parse_structured", "redact",
        "split_reasoning",
    ]
    for name in app.llm.__all__:
        assert getattr(app.llm, name) is not None
    json.dumps(app.llm.__all__)
