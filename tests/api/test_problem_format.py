"""Every 4xx the service sends is application/problem+json saying what is wrong and where, and the OpenAPI
document says so (issue 25 item 16): malformed HTTP, bodies that are not JSON, header text as sent."""

import json

import pytest

from tests.utils.problems import PROBLEM, assert_problem, raw_exchange
from tests.utils.submissions import submit


@pytest.mark.parametrize(
    "request_bytes",
    [
        b"GET /plans HTTP/1.1\r\nHost: x\r\nNo colon in this header\r\n\r\n",
        b"THIS IS NOT HTTP\r\n\r\n",
        b"GET /plans HTTP/1.1\r\nHost: x\r\nContent-Length: -5\r\n\r\n",
    ],
)
def test_malformed_http_is_answered_with_a_problem_and_the_connection_closed(server, request_bytes):
    head, _, body = raw_exchange(server.url, request_bytes).partition(b"\r\n\r\n")
    lines = head.decode().split("\r\n")
    assert lines[0] == "HTTP/1.1 400 Bad Request"
    headers = dict(line.lower().split(": ", 1) for line in lines[1:])
    assert headers["content-type"] == PROBLEM and headers["connection"] == "close"
    problem = json.loads(body)
    assert problem["type"] == "urn:t3:problem:malformed-http" and problem["status"] == 400
    assert "not valid HTTP/1.1" in problem["detail"]


@pytest.mark.parametrize(
    "body, line, column, why",
    [
        (b'{"scenario": ', 1, 14, "Expecting value"),
        (b'{"scenario": "household",\n "stl": eventually}', 2, 9, "Expecting value"),
        (b'{"scenario": "household" "stl": "x"}', 1, 26, "Expecting ',' delimiter"),
        (b'{"scenario": "house\xffhold"}', 1, 20, "byte 0xff at position 19 is not UTF-8"),  # was "There was an error parsing the body"
    ],
)
def test_a_body_that_is_not_json_names_the_line_and_column(client, body, line, column, why):
    response = client.post("/plans", content=body, headers={"Content-Type": "application/json"})
    problem = assert_problem(response, 422, "invalid-json")
    assert (problem["line"], problem["column"]) == (line, column)
    assert problem["detail"] == f"The request body is not valid JSON: {why} (line {line}, column {column})."
    assert "body." not in problem["detail"]  # was "body.64: JSON decode error"


@pytest.mark.parametrize(
    "content, content_type, why",
    [
        (b'{"scenario": "household"}', "text/plain", "this one came as 'text/plain'"),
        (b"[1, 2]", "application/json", "this one is an array"),
        (b"", "application/json", "this one is empty"),
    ],
)
def test_a_body_that_is_not_a_json_object_says_what_it_is(client, content, content_type, why):
    response = client.post("/plans", content=content, headers={"Content-Type": content_type})
    problem = assert_problem(response, 422, "body-not-json-object")
    assert why in problem["detail"] and "Content-Type: application/json" in problem["detail"]


def test_the_last_event_id_error_quotes_the_header_as_the_client_sent_it(client):
    plan_id = submit(client)
    response = client.get(f"/plans/{plan_id}/events", headers={"Last-Event-ID": "é12".encode()})
    problem = assert_problem(response, 422, "invalid-last-event-id")
    assert "got 'é12'" in problem["detail"] and "Ã" not in problem["detail"]


def test_openapi_declares_the_refusals_as_problems_only(client):
    spec = client.get("/openapi.json").json()
    problem = {"schema": {"$ref": "#/components/schemas/ProblemPublic"}}
    for path, operations in spec["paths"].items():
        for method, operation in operations.items():
            for status, response in operation["responses"].items():
                if int(status) >= 400:
                    assert response["content"] == {PROBLEM: problem}, (method, path, status)
    create = spec["paths"]["/plans"]["post"]["responses"]
    assert {"409", "413", "422", "429"} <= set(create)
    assert "422" in spec["paths"]["/plans/{plan_id}/cancel"]["post"]["responses"]  # a NUL in the id is refused
    assert "HTTPValidationError" not in spec["components"]["schemas"]
    assert spec["components"]["schemas"]["ProblemPublic"]["required"] == ["type", "title", "status"]
