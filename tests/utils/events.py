"""Reading GET /plans/{id}/events: a server-sent event stream parsed into events and comment lines."""

import json


def read_events(response, *, stop_after: int | None = None) -> tuple[list[dict], list[str]]:
    """Parse an event stream into events ({id, event, data}) and comment lines, until it ends."""
    events, comments, current = [], [], {}
    for line in response.iter_lines():
        if line.startswith(":"):
            comments.append(line)
        elif line == "":
            if "data" in current:
                events.append({"id": int(current["id"]), "event": current["event"], "data": json.loads(current["data"])})
                if stop_after is not None and len(events) == stop_after:
                    break
            current = {}
        else:
            field, _, value = line.partition(":")
            current[field] = value.removeprefix(" ")
    return events, comments
