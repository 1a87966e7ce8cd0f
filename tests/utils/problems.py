"""Refusals over HTTP: the problem+json media type and the check every refusal passes."""

import socket
from urllib.parse import urlsplit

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


def raw_exchange(url: str, request: bytes) -> bytes:
    """Send `request` bytes as they are on a fresh connection; everything the server answers until it closes."""
    address = urlsplit(url)
    with socket.create_connection((address.hostname, address.port), timeout=5) as connection:
        connection.sendall(request)
        answer = b""
        while chunk := connection.recv(65536):
            answer += chunk
    return answer
