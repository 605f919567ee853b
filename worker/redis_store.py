"""The job store of the distributed mode: a durable Redis reachable from workers on any machine.

It has the interface of the SQLite :class:`~worker.store.Store` (jobs, units with claims
and heartbeats, idempotency keys, hashed API keys, retention), with the same guarantees:

- every state change is one Lua script, which Redis runs atomically, so a claim, a heartbeat or a
  result write sees and changes the unit in one step;
- a unit's result is written only while ``claimed_by`` still names the writer (fencing token), so
  a unit taken over after its worker died completes exactly once;
- times come from the Redis server clock (``TIME``), so workers on machines whose clocks drift
  still agree on when a lease has expired.

Durability is Redis's: run it with AOF persistence (``appendonly yes``, as docker-compose.yml
does). The store may share the broker's Redis; its keys all start with ``prefix`` and never clash
with Celery's. Scripts compute key names, so this needs a single Redis (or a primary with
replicas), not Redis Cluster.

Layout (``P`` = prefix)::

    P job:<id>            hash: the job's fields (absent field = null)
    P unit:<id>:<idx>     hash: state, progress, payload, result, claimed_by, lease_until, ...
    P owner:<owner>       zset: job ids by created_at (listing, pagination)
    P idem:<owner>:<key>  string: job id of an Idempotency-Key
    P queued              zset: "<id>:<idx>" of queued units by age (probes first)
    P running             zset: "<id>:<idx>" of running units by lease expiry
    P finished            zset: finished job ids by finished_at (retention)
    P batch:<id>:<n>      hash: a batch a running unit hands out: state, payload, result, claimed_by, ...
    P batches:<id>        zset: the job's batch numbers (scored by number)
    P batchq              zset: "<id>:<n>" of claimable batches by when they are (created; lease expiry)
    P batchseq            string: the last batch number given
    P blob:<sha256>       string: content-addressed bytes (base64), e.g. a campaign zip
    P blobrefs:<sha256>   set: ids of the campaigns whose zip is that blob
    P campaign:<id>       hash: owner, sha256, created_at, meta (JSON)
    P campaigns:<owner>   zset: campaign ids by created_at
    P key:<id>            hash: API key name, hash, created_at, revoked_at
    P keyhash:<sha256>    string: API key id
    P keyids              zset: API key ids by created_at
"""

from __future__ import annotations

import base64
import hashlib
import json
import secrets
import time
import uuid

import redis
from redis.backoff import ExponentialBackoff
from redis.retry import Retry

from .store import ApiKey, Batch, IdempotencyConflict, Job, Unit, hash_key

_PRELUDE = r"""
local P = ARGV[1]
local function now()
  local t = redis.call('TIME')
  return tonumber(t[1]) + tonumber(t[2]) / 1000000
end
local function fmt(x) return string.format('%.6f', x) end
local function jkey(id) return P .. 'job:' .. id end
local function ukey(id, i) return P .. 'unit:' .. id .. ':' .. i end
local function split(m) return string.match(m, '^(.+):(%d+)$') end
local function active(state) return state == 'queued' or state == 'running' end
local function avg_progress(id)
  local n = tonumber(redis.call('HGET', jkey(id), 'units_total'))
  if not n or n == 0 then return 0 end
  local s = 0
  for i = 0, n - 1 do
    local u = redis.call('HMGET', ukey(id, i), 'state', 'progress')
    if u[1] == 'succeeded' then s = s + 1 else s = s + (tonumber(u[2]) or 0) end
  end
  return s / n
end
local function bkey(id, n) return P .. 'batch:' .. id .. ':' .. n end
-- the batches of a job go when it ends
local function drop_batches(id)
  for _, n in ipairs(redis.call('ZRANGE', P .. 'batches:' .. id, 0, -1)) do
    redis.call('DEL', bkey(id, n))
    redis.call('ZREM', P .. 'batchq', id .. ':' .. n)
  end
  redis.call('DEL', P .. 'batches:' .. id)
end
-- every queued or running unit of a job is cancelled and leaves the queues
local function stop_units(id, t)
  local n = tonumber(redis.call('HGET', jkey(id), 'units_total')) or 0
  for i = 0, n - 1 do
    local uk = ukey(id, i)
    if active(redis.call('HGET', uk, 'state')) then
      redis.call('HSET', uk, 'state', 'cancelled', 'finished_at', fmt(t))
      redis.call('HDEL', uk, 'lease_until')
    end
    redis.call('ZREM', P .. 'queued', id .. ':' .. i)
    redis.call('ZREM', P .. 'running', id .. ':' .. i)
  end
  drop_batches(id)
end
local function drop_job(id)
  local jk = jkey(id)
  local j = redis.call('HMGET', jk, 'owner', 'idempotency_key', 'units_total')
  if not j[1] then return 0 end
  local n = tonumber(j[3]) or 0
  for i = 0, n - 1 do
    redis.call('DEL', ukey(id, i))
    redis.call('ZREM', P .. 'queued', id .. ':' .. i)
    redis.call('ZREM', P .. 'running', id .. ':' .. i)
  end
  redis.call('ZREM', P .. 'owner:' .. j[1], id)
  if j[2] then
    local ik = P .. 'idem:' .. j[1] .. ':' .. j[2]
    if redis.call('GET', ik) == id then redis.call('DEL', ik) end
  end
  redis.call('ZREM', P .. 'finished', id)
  redis.call('DEL', jk)
  drop_batches(id)
  return 1
end
local function holds(id, i, worker)
  local u = redis.call('HMGET', ukey(id, i), 'state', 'claimed_by')
  return u[1] == 'running' and u[2] == worker
end
"""

_CREATE = r"""
local owner, kind, request, rhash, idem, id = ARGV[2], ARGV[3], ARGV[4], ARGV[5], ARGV[6], ARGV[7]
local n, probe = tonumber(ARGV[8]), ARGV[9]
if idem ~= '' then
  local ik = P .. 'idem:' .. owner .. ':' .. idem
  local prev = redis.call('GET', ik)
  if prev then
    local ph = redis.call('HGET', jkey(prev), 'request_hash')
    if ph then
      if ph ~= rhash then return {'conflict', prev} end
      return {'existing', prev}
    end
  end
  redis.call('SET', ik, id)
end
local t = now()
local jk = jkey(id)
redis.call('HSET', jk, 'id', id, 'owner', owner, 'kind', kind, 'state', 'queued', 'progress', '0',
           'request', request, 'request_hash', rhash, 'units_total', n, 'units_done', 0,
           'created_at', fmt(t), 'updated_at', fmt(t))
if idem ~= '' then redis.call('HSET', jk, 'idempotency_key', idem) end
-- health probes jump the queue: they measure pick-up, not the backlog
local score = t
if probe == '1' then score = t - 1e10 end
for i = 0, n - 1 do
  redis.call('HSET', ukey(id, i), 'state', 'queued', 'progress', '0', 'payload', ARGV[10 + i],
             'attempts', 0, 'created_at', fmt(score))
  redis.call('ZADD', P .. 'queued', fmt(score), id .. ':' .. i)
end
redis.call('ZADD', P .. 'owner:' .. owner, fmt(t), id)
return {'created', id}
"""

_CLAIM = r"""
local worker, lease, want_id, want_idx = ARGV[2], tonumber(ARGV[3]), ARGV[4], ARGV[5]
local t = now()
local function claimable(m)
  local id, i = split(m)
  if not id or not active(redis.call('HGET', jkey(id), 'state')) then return nil end
  local u = redis.call('HMGET', ukey(id, i), 'state', 'lease_until')
  if u[1] == 'queued' then return true end
  if u[1] == 'running' and u[2] and tonumber(u[2]) < t then return true end
  return false
end
local member = nil
if want_id ~= '' then
  local m = want_id .. ':' .. want_idx
  if claimable(m) then member = m end
else
  for _, m in ipairs(redis.call('ZRANGE', P .. 'queued', 0, 19)) do
    local ok = claimable(m)
    if ok then member = m break end
    if ok == nil then redis.call('ZREM', P .. 'queued', m) end  -- its job is gone or finished
  end
  if not member then
    for _, m in ipairs(redis.call('ZRANGEBYSCORE', P .. 'running', '-inf', fmt(t), 'LIMIT', 0, 20)) do
      if claimable(m) then member = m break end
    end
  end
end
if not member then return false end
local id, i = split(member)
local uk, jk = ukey(id, i), jkey(id)
redis.call('HSET', uk, 'state', 'running', 'claimed_by', worker, 'lease_until', fmt(t + lease), 'progress', '0')
redis.call('HINCRBY', uk, 'attempts', 1)
redis.call('HSETNX', uk, 'started_at', fmt(t))
redis.call('ZREM', P .. 'queued', member)
redis.call('ZADD', P .. 'running', fmt(t + lease), member)
if redis.call('HGET', jk, 'state') == 'queued' then
  redis.call('HSET', jk, 'state', 'running', 'updated_at', fmt(t))
  redis.call('HSETNX', jk, 'started_at', fmt(t))
end
local u = redis.call('HMGET', uk, 'payload', 'attempts')
return {id, i, redis.call('HGET', jk, 'kind'), u[1], u[2]}
"""

_HEARTBEAT = r"""
local id, i, worker, lease, progress = ARGV[2], ARGV[3], ARGV[4], tonumber(ARGV[5]), ARGV[6]
if not holds(id, i, worker) then return 0 end
local t = now()
redis.call('HSET', ukey(id, i), 'lease_until', fmt(t + lease))
redis.call('ZADD', P .. 'running', fmt(t + lease), id .. ':' .. i)
if progress ~= '' then
  redis.call('HSET', ukey(id, i), 'progress', progress)
  if redis.call('HGET', jkey(id), 'state') == 'running' then
    redis.call('HSET', jkey(id), 'progress', fmt(avg_progress(id)), 'updated_at', fmt(t))
  end
end
return 1
"""

_FINISH = r"""
local id, i, worker, result = ARGV[2], ARGV[3], ARGV[4], ARGV[5]
if not holds(id, i, worker) then return false end
local t = now()
local uk, jk = ukey(id, i), jkey(id)
redis.call('HSET', uk, 'state', 'succeeded', 'result', result, 'progress', '1', 'finished_at', fmt(t))
redis.call('HDEL', uk, 'lease_until')
redis.call('ZREM', P .. 'running', id .. ':' .. i)
local done = redis.call('HINCRBY', jk, 'units_done', 1)
redis.call('HSET', jk, 'updated_at', fmt(t), 'progress', fmt(avg_progress(id)))
local j = redis.call('HMGET', jk, 'state', 'units_total')
if j[1] ~= 'running' or done < tonumber(j[2]) then return false end
local out = {}
for k = 0, tonumber(j[2]) - 1 do out[k + 1] = redis.call('HGET', ukey(id, k), 'result') end
return out
"""

_COMPLETE = r"""
local id, result = ARGV[2], ARGV[3]
local jk = jkey(id)
if redis.call('HGET', jk, 'state') ~= 'running' then return 0 end
local t = now()
redis.call('HSET', jk, 'state', 'succeeded', 'result', result, 'progress', '1',
           'finished_at', fmt(t), 'updated_at', fmt(t))
redis.call('ZADD', P .. 'finished', fmt(t), id)
-- unit results are merged into the job result: keep the store small
local n = tonumber(redis.call('HGET', jk, 'units_total')) or 0
for k = 0, n - 1 do redis.call('HDEL', ukey(id, k), 'result') end
drop_batches(id)
return 1
"""

_FAIL = r"""
local id, i, worker, err = ARGV[2], ARGV[3], ARGV[4], ARGV[5]
local t = now()
if i ~= '' then
  if not holds(id, i, worker) then return 0 end
  redis.call('HSET', ukey(id, i), 'state', 'failed', 'finished_at', fmt(t))
  redis.call('HDEL', ukey(id, i), 'lease_until')
  redis.call('ZREM', P .. 'running', id .. ':' .. i)
end
stop_units(id, t)
local jk = jkey(id)
if not active(redis.call('HGET', jk, 'state')) then return 0 end
redis.call('HSET', jk, 'state', 'failed', 'error', err, 'finished_at', fmt(t), 'updated_at', fmt(t))
redis.call('ZADD', P .. 'finished', fmt(t), id)
return 1
"""

_CANCEL = r"""
local id = ARGV[2]
local jk = jkey(id)
local state = redis.call('HGET', jk, 'state')
if not state then return 0 end
if active(state) then
  local t = now()
  redis.call('HSET', jk, 'state', 'cancelled', 'finished_at', fmt(t), 'updated_at', fmt(t))
  redis.call('ZADD', P .. 'finished', fmt(t), id)
  stop_units(id, t)
end
return 1
"""

_DELETE = r"""
return drop_job(ARGV[2])
"""

_RELEASE = r"""
local id, i, worker = ARGV[2], ARGV[3], ARGV[4]
if not holds(id, i, worker) then return 0 end
local uk = ukey(id, i)
redis.call('HSET', uk, 'state', 'queued')
redis.call('HDEL', uk, 'claimed_by', 'lease_until')
-- a run given back by a worker that shuts down is not a failed attempt
if tonumber(redis.call('HGET', uk, 'attempts') or '0') > 0 then redis.call('HINCRBY', uk, 'attempts', -1) end
redis.call('ZREM', P .. 'running', id .. ':' .. i)
redis.call('ZADD', P .. 'queued', redis.call('HGET', uk, 'created_at'), id .. ':' .. i)
return 1
"""

_REQUEUE = r"""
local prefix = ARGV[2]
local keep = {}
for k = 3, #ARGV do keep[ARGV[k]] = true end
local n = 0
for _, m in ipairs(redis.call('ZRANGE', P .. 'running', 0, -1)) do
  local id, i = split(m)
  local uk = ukey(id, i)
  local u = redis.call('HMGET', uk, 'state', 'claimed_by', 'created_at')
  if u[1] == 'running' and u[2] and string.sub(u[2], 1, #prefix) == prefix and not keep[u[2]] then
    redis.call('HSET', uk, 'state', 'queued')
    redis.call('HDEL', uk, 'claimed_by', 'lease_until')
    redis.call('ZREM', P .. 'running', m)
    redis.call('ZADD', P .. 'queued', u[3], m)
    n = n + 1
  end
end
return n
"""

_PURGE = r"""
local cutoff = now() - tonumber(ARGV[2])
local n = 0
local keep = math.max(1, math.ceil(tonumber(ARGV[2])))
for _, id in ipairs(redis.call('ZRANGEBYSCORE', P .. 'finished', '-inf', fmt(cutoff))) do
  -- a tombstone (owner only) tells a late reader that the job expired (410), for as long again
  local owner = redis.call('HGET', jkey(id), 'owner')
  if owner then redis.call('SET', P .. 'expired:' .. id, owner, 'EX', keep) end
  n = n + drop_job(id)
  redis.call('ZREM', P .. 'finished', id)
end
return n
"""

_REVOKE = r"""
local kk = P .. 'key:' .. ARGV[2]
if redis.call('EXISTS', kk) == 0 or redis.call('HEXISTS', kk, 'revoked_at') == 1 then return 0 end
redis.call('HSET', kk, 'revoked_at', fmt(now()))
return 1
"""

_DELETE_CAMPAIGN = r"""
local id = ARGV[2]
local ck = P .. 'campaign:' .. id
local c = redis.call('HMGET', ck, 'owner', 'sha256')
if not c[1] then return 0 end
redis.call('DEL', ck)
redis.call('ZREM', P .. 'campaigns:' .. c[1], id)
local refs = P .. 'blobrefs:' .. c[2]
redis.call('SREM', refs, id)
-- the zip goes with the last campaign that holds it
if redis.call('SCARD', refs) == 0 then redis.call('DEL', refs, P .. 'blob:' .. c[2]) end
return 1
"""

_ADD_BATCHES = r"""
local id = ARGV[2]
local t = now()
local out = {}
for k = 3, #ARGV do
  local n = redis.call('INCR', P .. 'batchseq')
  redis.call('HSET', bkey(id, n), 'state', 'pending', 'payload', ARGV[k], 'attempts', 0, 'created_at', fmt(t))
  redis.call('ZADD', P .. 'batches:' .. id, n, n)
  redis.call('ZADD', P .. 'batchq', fmt(t), id .. ':' .. n)
  out[#out + 1] = n
end
return out
"""

_CLAIM_BATCH = r"""
local worker, lease, want_id, want_n = ARGV[2], tonumber(ARGV[3]), ARGV[4], ARGV[5]
local t = now()
-- true: claimable; false: not now; nil: its job is not running (never again)
local function claimable(id, n)
  if redis.call('HGET', jkey(id), 'state') ~= 'running' then return nil end
  local b = redis.call('HMGET', bkey(id, n), 'state', 'lease_until')
  if b[1] == 'pending' then return true end
  if b[1] == 'running' and b[2] and tonumber(b[2]) < t then return true end
  return false
end
local id, n = nil, nil
if want_id ~= '' and want_n ~= '' then
  if claimable(want_id, want_n) then id, n = want_id, want_n end
elseif want_id ~= '' then
  for _, k in ipairs(redis.call('ZRANGE', P .. 'batches:' .. want_id, 0, -1)) do
    if claimable(want_id, k) then id, n = want_id, k break end
  end
else
  for _, m in ipairs(redis.call('ZRANGEBYSCORE', P .. 'batchq', '-inf', fmt(t), 'LIMIT', 0, 20)) do
    local mid, mn = split(m)
    local ok = claimable(mid, mn)
    if ok then id, n = mid, mn break end
    if ok == nil then redis.call('ZREM', P .. 'batchq', m) end
  end
end
if not id then return false end
local bk = bkey(id, n)
redis.call('HSET', bk, 'state', 'running', 'claimed_by', worker, 'lease_until', fmt(t + lease))
redis.call('HINCRBY', bk, 'attempts', 1)
redis.call('ZADD', P .. 'batchq', fmt(t + lease), id .. ':' .. n)
return {id, n, redis.call('HGET', bk, 'payload')}
"""

_RENEW_BATCH = r"""
local id, n, worker, lease = ARGV[2], ARGV[3], ARGV[4], tonumber(ARGV[5])
if redis.call('HGET', jkey(id), 'state') ~= 'running' then return 0 end
local b = redis.call('HMGET', bkey(id, n), 'state', 'claimed_by')
if b[1] ~= 'running' or b[2] ~= worker then return 0 end
local t = now()
redis.call('HSET', bkey(id, n), 'lease_until', fmt(t + lease))
redis.call('ZADD', P .. 'batchq', fmt(t + lease), id .. ':' .. n)
return 1
"""

_FINISH_BATCH = r"""
local id, n, result = ARGV[2], ARGV[3], ARGV[4]
local state = redis.call('HGET', bkey(id, n), 'state')
if not state or state == 'done' then return 0 end
redis.call('HSET', bkey(id, n), 'state', 'done', 'result', result)
redis.call('HDEL', bkey(id, n), 'lease_until')
redis.call('ZREM', P .. 'batchq', id .. ':' .. n)
return 1
"""

_RELEASE_BATCH = r"""
local id, n, worker = ARGV[2], ARGV[3], ARGV[4]
local bk = bkey(id, n)
local b = redis.call('HMGET', bk, 'state', 'claimed_by', 'created_at', 'attempts')
if b[1] ~= 'running' or b[2] ~= worker then return 0 end
redis.call('HSET', bk, 'state', 'pending')
redis.call('HDEL', bk, 'claimed_by', 'lease_until')
if tonumber(b[4] or '0') > 0 then redis.call('HINCRBY', bk, 'attempts', -1) end
redis.call('ZADD', P .. 'batchq', b[3], id .. ':' .. n)
return 1
"""

_DROP_BATCHES = r"""
local id = ARGV[2]
if #ARGV == 2 then drop_batches(id) return 1 end
for k = 3, #ARGV do
  redis.call('DEL', bkey(id, ARGV[k]))
  redis.call('ZREM', P .. 'batchq', id .. ':' .. ARGV[k])
  redis.call('ZREM', P .. 'batches:' .. id, ARGV[k])
end
return 1
"""

_FLOATS = ("progress", "created_at", "started_at", "finished_at", "updated_at")
_INTS = ("units_total", "units_done")
_JOB_FIELDS = ("id", "owner", "kind", "state", "progress", "request", "result", "error", "idempotency_key",
               "request_hash", "units_total", "units_done", "created_at", "started_at", "finished_at", "updated_at",
               "request_id")


def _job(h: dict) -> Job:
    values = {}
    for name in _JOB_FIELDS:
        v = h.get(name)
        if v is not None and name in _FLOATS:
            v = float(v)
        elif name in _INTS:
            v = int(v or 0)
        values[name] = v
    return Job(**values)


class RedisStore:
    """The job store in the Redis at ``url``.

    Parameters
    ----------
    url : str
        ``redis://[:password@]host:port/db`` (or ``rediss://`` for TLS).
    lease_s : float
        How long a claim lasts without a heartbeat [s].
    prefix : str
        Prefix of every key of the store.
    """

    def __init__(self, url: str, lease_s: float = 10.0, prefix: str = "millstab:store:"):
        self.url = url
        self.lease_s = float(lease_s)
        self.prefix = prefix
        # a brief network or fail-over hiccup is retried here; a longer outage reaches the
        # caller as redis.ConnectionError, which the workers treat as "try again later"
        self.r = redis.Redis.from_url(
            url, decode_responses=True, socket_timeout=30, socket_connect_timeout=10,
            health_check_interval=30,
            retry=Retry(ExponentialBackoff(cap=1.0, base=0.05), 4),
            retry_on_error=[redis.ConnectionError, redis.TimeoutError],
        )
        self._scripts = {name: self.r.register_script(_PRELUDE + src) for name, src in (
            ("create", _CREATE), ("claim", _CLAIM), ("heartbeat", _HEARTBEAT), ("finish", _FINISH),
            ("complete", _COMPLETE), ("fail", _FAIL), ("cancel", _CANCEL), ("delete", _DELETE),
            ("release", _RELEASE), ("requeue", _REQUEUE), ("purge", _PURGE), ("revoke", _REVOKE),
            ("delete_campaign", _DELETE_CAMPAIGN), ("add_batches", _ADD_BATCHES), ("claim_batch", _CLAIM_BATCH),
            ("renew_batch", _RENEW_BATCH), ("finish_batch", _FINISH_BATCH), ("release_batch", _RELEASE_BATCH),
            ("drop_batches", _DROP_BATCHES),
        )}

    def _run(self, name: str, *args):
        return self._scripts[name](keys=[], args=[self.prefix, *args])

    def _k(self, *parts: str) -> str:
        return self.prefix + ":".join(str(p) for p in parts)

    def _now(self) -> float:
        s, us = self.r.time()
        return s + us / 1e6

    def close(self) -> None:
        self.r.close()

    # ------------------------------------------------------------------ jobs
    def create_job(self, owner: str, kind: str, request: str, payloads: list[str], req_hash: str,
                   idempotency_key: str | None = None, request_id: str | None = None) -> tuple[Job, bool]:
        """Insert a queued job with one unit per payload; see :meth:`Store.create_job`."""
        job_id = uuid.uuid4().hex
        outcome, jid = self._run("create", owner, kind, request, req_hash, idempotency_key or "", job_id,
                                 len(payloads), "1" if kind == "ping" else "0", *payloads)
        if outcome == "conflict":
            raise IdempotencyConflict(jid)
        if outcome == "created" and request_id:
            # for the log lines only: a worker that claims the job first logs it without
            self.r.hset(self._k("job", jid), "request_id", request_id)
        job = self.get_job(jid)
        return job, outcome == "created"

    def idempotent_job(self, owner: str, idempotency_key: str) -> Job | None:
        """The job ``owner`` submitted with ``idempotency_key``, if any."""
        job_id = self.r.get(self._k("idem", owner, idempotency_key))
        return None if job_id is None else self.get_job(job_id, owner)

    def get_job(self, job_id: str, owner: str | None = None) -> Job | None:
        h = self.r.hgetall(self._k("job", job_id))
        if not h or (owner is not None and h.get("owner") != owner):
            return None
        return _job(h)

    def list_jobs(self, owner: str, limit: int, offset: int) -> tuple[list[Job], int]:
        zkey = self._k("owner", owner)
        with self.r.pipeline(transaction=False) as p:
            p.zcard(zkey)
            p.zrevrange(zkey, offset, offset + limit - 1)
            total, ids = p.execute()
        if not ids:
            return [], int(total)
        with self.r.pipeline(transaction=False) as p:
            for i in ids:
                p.hgetall(self._k("job", i))
            rows = p.execute()
        return [_job(h) for h in rows if h], int(total)

    def active_jobs(self, owner: str) -> int:
        """How many jobs of ``owner`` are queued or running (reads the state of each of the
        owner's stored jobs)."""
        ids = self.r.zrange(self._k("owner", owner), 0, -1)
        if not ids:
            return 0
        with self.r.pipeline(transaction=False) as p:
            for i in ids:
                p.hget(self._k("job", i), "state")
            states = p.execute()
        return sum(1 for s in states if s in ("queued", "running"))

    def unfinished_jobs(self) -> list[str]:
        """Ids of the queued and running jobs (all owners)."""
        members = self.r.zrange(self._k("queued"), 0, -1) + self.r.zrange(self._k("running"), 0, -1)
        return sorted({m.rsplit(":", 1)[0] for m in members})

    def cancel_job(self, job_id: str) -> Job | None:
        self._run("cancel", job_id)
        return self.get_job(job_id)

    def delete_job(self, job_id: str) -> None:
        self._run("delete", job_id)

    def job_state(self, job_id: str) -> str | None:
        return self.r.hget(self._k("job", job_id), "state")

    def unit_rows(self, job_id: str) -> list[dict]:
        total = self.r.hget(self._k("job", job_id), "units_total")
        if total is None:
            return []
        with self.r.pipeline(transaction=False) as p:
            for i in range(int(total)):
                p.hgetall(self._k("unit", job_id, i))
            rows = p.execute()
        out = []
        for i, h in enumerate(rows):
            out.append({
                "job_id": job_id, "idx": i, "state": h.get("state"), "progress": float(h.get("progress", 0)),
                "claimed_by": h.get("claimed_by"), "attempts": int(h.get("attempts", 0)),
                "started_at": _f(h.get("started_at")), "finished_at": _f(h.get("finished_at")),
            })
        return out

    # ------------------------------------------------------------------ units (worker side)
    def claim(self, worker_id: str, job_id: str | None = None, idx: int | None = None) -> Unit | None:
        """Claim ``(job_id, idx)`` if given, else the oldest claimable unit; see :meth:`Store.claim`."""
        got = self._run("claim", worker_id, self.lease_s, job_id or "", "" if idx is None else int(idx))
        if not got:
            return None
        jid, i, kind, payload, attempts = got
        return Unit(jid, int(i), kind, payload, int(attempts), worker_id)

    def unit_status(self, job_id: str, idx: int) -> tuple[str, float | None] | None:
        state, lease = self.r.hmget(self._k("unit", job_id, idx), "state", "lease_until")
        return None if state is None else (state, _f(lease))

    def heartbeat(self, unit: Unit, progress: float | None = None) -> bool:
        return bool(self._run("heartbeat", unit.job_id, unit.idx, unit.claimed_by, self.lease_s,
                              "" if progress is None else repr(float(progress))))

    def finish_unit(self, unit: Unit, result: str) -> list[str] | None:
        got = self._run("finish", unit.job_id, unit.idx, unit.claimed_by, result)
        return list(got) if got else None

    def complete_job(self, job_id: str, result: str) -> bool:
        return bool(self._run("complete", job_id, result))

    def fail_job(self, unit: Unit | None, job_id: str, error: str) -> bool:
        if unit is None:
            return bool(self._run("fail", job_id, "", "", error))
        return bool(self._run("fail", job_id, unit.idx, unit.claimed_by, error))

    def release(self, unit: Unit) -> None:
        self._run("release", unit.job_id, unit.idx, unit.claimed_by)

    # ------------------------------------------------------------------ batches (work a unit hands out)
    def add_batches(self, job_id: str, payloads: list[str]) -> list[int]:
        """See :meth:`Store.add_batches`."""
        if not payloads:
            return []
        return [int(n) for n in self._run("add_batches", job_id, *payloads)]

    def claim_batch(self, worker_id: str, job_id: str | None = None, batch_id: int | None = None) -> Batch | None:
        """See :meth:`Store.claim_batch` (``batch_id`` needs ``job_id`` here)."""
        if batch_id is not None and job_id is None:
            raise ValueError("claim_batch: batch_id needs its job_id")
        got = self._run("claim_batch", worker_id, self.lease_s, job_id or "", "" if batch_id is None else int(batch_id))
        if not got:
            return None
        jid, n, payload = got
        return Batch(jid, int(n), payload, worker_id)

    def renew_batch(self, batch: Batch) -> bool:
        """See :meth:`Store.renew_batch`."""
        return bool(self._run("renew_batch", batch.job_id, batch.id, batch.claimed_by, self.lease_s))

    def finish_batch(self, batch: Batch, result: str) -> bool:
        """See :meth:`Store.finish_batch`."""
        return bool(self._run("finish_batch", batch.job_id, batch.id, result))

    def release_batch(self, batch: Batch) -> None:
        """See :meth:`Store.release_batch`."""
        self._run("release_batch", batch.job_id, batch.id, batch.claimed_by)

    def batch_results(self, job_id: str, ids: list[int]) -> dict[int, str]:
        """See :meth:`Store.batch_results`."""
        if not ids:
            return {}
        with self.r.pipeline(transaction=False) as p:
            for n in ids:
                p.hmget(self._k("batch", job_id, int(n)), "state", "result")
            rows = p.execute()
        return {int(n): res for n, (state, res) in zip(ids, rows) if state == "done"}

    def drop_batches(self, job_id: str, ids: list[int] | None = None) -> None:
        """See :meth:`Store.drop_batches`."""
        if ids is not None and not ids:
            return
        self._run("drop_batches", job_id, *([] if ids is None else [int(n) for n in ids]))

    def batch_rows(self, job_id: str) -> list[dict]:
        """See :meth:`Store.batch_rows`."""
        ids = [int(n) for n in self.r.zrange(self._k("batches", job_id), 0, -1)]
        with self.r.pipeline(transaction=False) as p:
            for n in ids:
                p.hmget(self._k("batch", job_id, n), "state", "claimed_by", "attempts")
            rows = p.execute() if ids else []
        return [{"id": n, "job_id": job_id, "state": st, "claimed_by": c, "attempts": int(a or 0)}
                for n, (st, c, a) in zip(ids, rows) if st is not None]

    def live_workers(self, within_s: float) -> list[str]:
        """See :meth:`Store.live_workers`."""
        return sorted(self.r.zrangebyscore(self._k("workers"), f"{self._now() - within_s:.6f}", "+inf"))

    def requeue_claims(self, prefix: str, keep: set[str] = frozenset()) -> int:
        return int(self._run("requeue", prefix, *sorted(keep)))

    def running_claims(self, prefix: str) -> set[str]:
        members = self.r.zrange(self._k("running"), 0, -1)
        with self.r.pipeline(transaction=False) as p:
            for m in members:
                jid, i = m.rsplit(":", 1)
                p.hget(self._k("unit", jid, i), "claimed_by")
            owners = p.execute() if members else []
        return {c for c in owners if c and c.startswith(prefix)}

    def running_units(self, prefix: str) -> list[tuple[str, int, str]]:
        """See :meth:`Store.running_units`."""
        members = self.r.zrange(self._k("running"), 0, -1)
        with self.r.pipeline(transaction=False) as p:
            for m in members:
                jid, i = m.rsplit(":", 1)
                p.hget(self._k("unit", jid, i), "claimed_by")
            owners = p.execute() if members else []
        out = []
        for m, c in zip(members, owners):
            if c and c.startswith(prefix):
                jid, i = m.rsplit(":", 1)
                out.append((jid, int(i), c))
        return out

    def queued_units(self, older_than_s: float) -> list[tuple[str, int]]:
        """See :meth:`Store.queued_units` (probes, scored first, are left out)."""
        members = self.r.zrangebyscore(self._k("queued"), 1.0, f"{self._now() - older_than_s:.6f}")
        return [(m.rsplit(":", 1)[0], int(m.rsplit(":", 1)[1])) for m in members]

    def expired_units(self) -> list[tuple[str, int]]:
        members = self.r.zrangebyscore(self._k("running"), "-inf", f"{self._now():.6f}")
        out = []
        for m in members:
            jid, i = m.rsplit(":", 1)
            if self.job_state(jid) == "running":
                out.append((jid, int(i)))
        return out

    def purge(self, older_than_s: float) -> int:
        return int(self._run("purge", float(older_than_s)))

    # ------------------------------------------------------------------ content-addressed blobs
    def put_blob(self, data: bytes) -> str:
        """See :meth:`Store.put_blob` (kept as base64 text: the client decodes replies as text)."""
        digest = hashlib.sha256(data).hexdigest()
        self.r.set(self._k("blob", digest), base64.b64encode(data).decode("ascii"), nx=True)
        return digest

    def get_blob(self, digest: str) -> bytes | None:
        text = self.r.get(self._k("blob", digest))
        return None if text is None else base64.b64decode(text)

    # ------------------------------------------------------------------ campaigns
    def put_campaign(self, meta: dict, data: bytes) -> dict:
        """See :meth:`Store.put_campaign`: the zip, its reference and the metadata are written
        in one MULTI/EXEC transaction, so either all are stored or none."""
        digest = hashlib.sha256(data).hexdigest()
        meta = {**meta, "sha256": digest}
        with self.r.pipeline(transaction=True) as p:
            p.set(self._k("blob", digest), base64.b64encode(data).decode("ascii"), nx=True)
            p.sadd(self._k("blobrefs", digest), meta["id"])
            p.hset(self._k("campaign", meta["id"]), mapping={
                "owner": meta["owner"], "sha256": digest, "created_at": repr(float(meta["created_at"])),
                "meta": json.dumps(meta)})
            p.zadd(self._k("campaigns", meta["owner"]), {meta["id"]: float(meta["created_at"])})
            p.execute()
        return meta

    def get_campaign(self, campaign_id: str, owner: str | None = None) -> dict | None:
        """See :meth:`Store.get_campaign`."""
        got_owner, meta = self.r.hmget(self._k("campaign", campaign_id), "owner", "meta")
        if meta is None or (owner is not None and got_owner != owner):
            return None
        return json.loads(meta)

    def list_campaigns(self, owner: str) -> list[dict]:
        """See :meth:`Store.list_campaigns`."""
        ids = self.r.zrevrange(self._k("campaigns", owner), 0, -1)
        if not ids:
            return []
        with self.r.pipeline(transaction=False) as p:
            for i in ids:
                p.hget(self._k("campaign", i), "meta")
            metas = p.execute()
        return [json.loads(m) for m in metas if m is not None]

    def delete_campaign(self, campaign_id: str) -> bool:
        """See :meth:`Store.delete_campaign`."""
        return bool(self._run("delete_campaign", campaign_id))

    # ------------------------------------------------------------------ monitoring
    def worker_beat(self, worker_id: str) -> None:
        """Record that worker ``worker_id`` is alive now (see :meth:`Store.worker_beat`)."""
        now = self._now()
        with self.r.pipeline(transaction=True) as p:
            p.zadd(self._k("workers"), {worker_id: now})
            p.zremrangebyscore(self._k("workers"), "-inf", now - 86400.0)
            p.execute()

    def snapshot(self):
        """Counts and durations for the metrics (see :meth:`Store.snapshot`): one scan over the
        job hashes, so its cost grows with the jobs kept (``MILLSTAB_RESULT_TTL_DAYS``)."""
        from .store import Snapshot

        fields = ("kind", "state", "started_at", "finished_at", "units_total")
        keys = list(self.r.scan_iter(match=self._k("job", "*"), count=1000))
        with self.r.pipeline(transaction=False) as p:
            for k in keys:
                p.hmget(k, *fields)
            rows = p.execute() if keys else []
        jobs, unit_keys = [], []
        for k, (kind, state, started, finished, total) in zip(keys, rows):
            if kind is None or kind == "ping":
                continue
            jobs.append((kind, state, _f(started), _f(finished)))
            jid = k[len(self._k("job", "")):]
            unit_keys += [(kind, self._k("unit", jid, i)) for i in range(int(total or 0))]
        with self.r.pipeline(transaction=False) as p:
            for _, uk in unit_keys:
                p.hmget(uk, "state", "attempts", "started_at", "finished_at")
            urows = p.execute() if unit_keys else []
        units = [(kind, st, int(att or 0), _f(s0), _f(s1))
                 for (kind, _), (st, att, s0, s1) in zip(unit_keys, urows) if st is not None]
        workers = dict(self.r.zrange(self._k("workers"), 0, -1, withscores=True))
        return Snapshot.build(jobs, units, workers, self._now())

    def expired(self, job_id: str, owner: str | None = None) -> bool:
        """See :meth:`Store.expired`."""
        got = self.r.get(self._k("expired", job_id))
        return got is not None and (owner is None or got == owner)

    # ------------------------------------------------------------------ API keys
    def create_key(self, name: str) -> tuple[ApiKey, str]:
        # 128 random bits: two keys never share an id (an id names the owner of its jobs)
        key_id = secrets.token_hex(16)
        secret = f"msk_{key_id}_{secrets.token_urlsafe(24)}"
        now = time.time()
        if not self.r.hsetnx(self._k("key", key_id), "hash", hash_key(secret)):
            raise RuntimeError(f"API key id {key_id} exists already")  # never with 128 random bits
        with self.r.pipeline(transaction=True) as p:
            p.hset(self._k("key", key_id), mapping={"name": name, "hash": hash_key(secret), "created_at": repr(now)})
            p.set(self._k("keyhash", hash_key(secret)), key_id)
            p.zadd(self._k("keyids"), {key_id: now})
            p.execute()
        return ApiKey(key_id, name, now, None), secret

    def list_keys(self) -> list[ApiKey]:
        ids = self.r.zrange(self._k("keyids"), 0, -1)
        out = []
        for key_id in ids:
            h = self.r.hgetall(self._k("key", key_id))
            if h:
                out.append(ApiKey(key_id, h["name"], float(h["created_at"]), _f(h.get("revoked_at"))))
        return out

    def revoke_key(self, key_id: str) -> bool:
        return bool(self._run("revoke", key_id))

    def owner_of_key(self, secret: str) -> str | None:
        key_id = self.r.get(self._k("keyhash", hash_key(secret)))
        if key_id is None or self.r.hexists(self._k("key", key_id), "revoked_at"):
            return None
        return f"key:{key_id}"


def _f(v) -> float | None:
    return None if v is None else float(v)
