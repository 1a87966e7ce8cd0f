"""Refusals over HTTP: the problem+json media type and the check every refusal passes."""

import httpx2

PROBLEM = "application/problem+json"


def assert_problem(response: httpx2.Response, status: int, kind: str) -> dict:
    assert response.status_code == status, response.text
    assert response.headers["content-type"] == PROBLEM
    body = response.json()
    assert body["type"] == f"urn:t3:problem:{kind}"
    assert body["status"] == status
    assert body["title"] and body["detail"]
    return body
