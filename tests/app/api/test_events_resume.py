"""Server-sent events resume after a reconnect: with Last-Event-ID the state already seen is not
sent again (the stream of a restarted API goes on where the client left it)."""

from __future__ import annotations

import anyio
import pytest

pytestmark = pytest.mark.anyio


async def _stream(client, url, headers=None) -> list[tuple[str, str | None]]:
    out, event, eid = [], None, None
    async with client.stream("GET", url, headers=headers or {}) as s:
        async for line in s.aiter_lines():
            if line.startswith("event: "):
                event = line[7:]
            elif line.startswith("id: "):
                eid = line[4:]
            elif line.startswith("data: "):
                out.append((event, eid))
                eid = None
    return out


async def test_last_event_id_skips_what_the_client_has_seen(client, lobe_request):
    loc = (await client.post("/v1/lobes", json=lobe_request(count=30))).headers["location"]
    for _ in range(600):
        if (await client.get(loc)).json()["state"] == "succeeded":
            break
        await anyio.sleep(0.05)
    fresh = await _stream(client, loc + "/events")
    assert [e for e, _ in fresh] == ["progress", "end"]
    last_id = fresh[0][1]
    resumed = await _stream(client, loc + "/events", {"Last-Event-ID": last_id})
    assert [e for e, _ in resumed] == ["end"]  # nothing new since that id
    older = await _stream(client, loc + "/events", {"Last-Event-ID": repr(float(last_id) - 1.0)})
    assert [e for e, _ in older] == ["progress", "end"]
    junk = await _stream(client, loc + "/events", {"Last-Event-ID": "not-an-id"})
    assert [e for e, _ in junk] == ["progress", "end"]
