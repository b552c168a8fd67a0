"""Schemathesis hooks for `tests/contract/run.sh`: the rules of POST /v1/jobs that a schema
cannot state, applied to every generated submission so that schema-valid requests are ones
the server can accept. Everything else schemathesis generates is left as it is.

- `file` must be an image that decodes: a schema can name media types, not require that the
  bytes decode, so each generated `file` is replaced by a small real PNG (a different one per
  case, drawn here).
- Which options a job takes depends on its kind, which the schema cannot tie to the parts: a
  case whose options name `fps` or the `clip` output becomes a clip job (two PNG parts of one
  size; `freeze`, and outputs other than clip and svg, dropped, since a clip takes none), and
  any other an image job of one PNG (the `clip` output dropped).
- `init` (a part, or `options.init`) must be a drawing of the image's size or a succeeded job
  of the caller: random bytes and random job ids cannot be, so generated ones are dropped
  (resumes are covered by the service tests), and with them `frozen_strokes`, which need one.
- `webhook_url` must name a host on the server's allow-list, which is configuration: dropped.
- `Idempotency-Key`: one key with other parts is refused (422) by design; each generated key
  is made unique so that a repeat of a short random key is not read as a reuse.
- `Prefer: wait=N` would hold each case for up to N seconds: dropped to keep the run short;
  for the same reason valid `iterations` and `time_limit` are capped at 40 and 5 s (each job's
  event stream is followed to its end).

Options that break the schema (a negative case, which the server must refuse) are left exactly
as generated: the hooks change only submissions whose options the schema accepts.
"""

import os
import random
import struct
import uuid
import zlib

import jsonschema_rs
import schemathesis
import yaml

_SPEC = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "openapi.yaml")
with open(_SPEC, encoding="utf-8") as f:
    _OPTIONS = jsonschema_rs.Draft202012Validator(
        yaml.safe_load(f)["components"]["schemas"]["SubmitOptions"], validate_formats=True
    )


def png(seed):
    """A 24x24 8-bit grey PNG: paper with one dark bar whose place depends on `seed`."""
    rng = random.Random(seed)
    w = h = 24
    y0 = rng.randrange(4, 16)
    rows = b"".join(
        b"\x00" + bytes(20 if y0 <= y < y0 + 3 and 3 <= x < 21 else 250 for x in range(w))
        for y in range(h)
    )

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(rows))
        + chunk(b"IEND", b"")
    )


def _submission(context):
    op = context.operation
    return op is not None and op.method.upper() == "POST" and op.path == "/v1/jobs"


@schemathesis.hook
def map_body(context, body):
    if not _submission(context) or not isinstance(body, dict):
        return body
    opts = body.get("options", {})
    if not isinstance(opts, dict) or not _OPTIONS.is_valid(opts):
        return body
    files = body.get("file", [b""])
    if not isinstance(files, list) or not all(isinstance(f, (bytes, str)) for f in files):
        return body
    if not isinstance(body.get("init", b""), (bytes, str)):
        return body
    body = dict(body)
    outputs = opts.get("outputs") if isinstance(opts.get("outputs"), list) else None
    clip = "fps" in opts or (outputs is not None and "clip" in outputs)
    if clip:
        body["file"] = [png(random.getrandbits(32)), png(random.getrandbits(32))]
    else:
        body["file"] = png(random.getrandbits(32))
    body.pop("init", None)
    if "options" in body:
        opts = dict(opts)
        for key in ("init", "frozen_strokes", "webhook_url"):
            opts.pop(key, None)
        if clip:
            opts.pop("freeze", None)
            kept = [o for o in (outputs or []) if o in ("clip", "svg")]
            if outputs is not None:
                opts["outputs"] = sorted(set(kept) | {"clip"})
        elif outputs is not None:
            kept = [o for o in outputs if o != "clip"]
            if any(o in ("svg", "json") for o in kept):
                opts["outputs"] = kept
            else:
                opts.pop("outputs")
        if "iterations" in opts:
            opts["iterations"] = min(opts["iterations"], 40)
        if "time_limit" in opts:
            opts["time_limit"] = min(opts["time_limit"], 5.0)
        body["options"] = opts
    return body


@schemathesis.hook
def map_headers(context, headers):
    if not _submission(context) or not headers:
        return headers
    headers = dict(headers)
    if "Idempotency-Key" in headers:
        headers["Idempotency-Key"] = f"st-{uuid.uuid4()}"
    headers.pop("Prefer", None)
    return headers
