#!/usr/bin/env python3
"""Load test of `linesplat serve` on the loopback interface (Python standard library only).

What it does, bounded in count and in time (--max-seconds, default 1200):
  1. makes --distinct 512 px drawings (random cubic strokes as linesplat JSON, drawn with
     `linesplat render`);
  2. starts `linesplat serve` on 127.0.0.1 (any free port) in a temporary data directory;
  3. overhead: for --compare of the drawings, `linesplat vectorize` (wall time and the time its
     summary line reports) then the same drawing and seed through the service (submit to
     `done`), interleaved so that the machine's changing load hits both alike;
  4. the load: --jobs concurrent submissions (drawings reused round-robin), --listeners SSE
     listeners spread over the jobs, and a poller timing `GET /v1/jobs/{id}` until every job
     has ended;
  5. prints throughput (jobs/min), GET latency p50/p99, submission latency, SSE delivery
     (listeners that saw `done`, events, and event ids a listener missed), the server's peak
     RSS (VmHWM), and the overhead.

Several nodes: --nodes N --database-url postgres://... starts N servers on one (empty)
PostgreSQL database and one shared data directory (blobs); submissions, listeners and the
poller are spread round-robin over the nodes (the overhead comparison talks to the first).

Usage: python3 scripts/load.py --bin target/release/linesplat [--jobs 50] [--listeners 200]
       [--nodes 2 --database-url postgres://USER:PASSWORD@127.0.0.1/EMPTY_DB]
Only 127.0.0.1 (and the given database) is ever contacted.
"""

import argparse
import http.client
import json
import os
import random
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid


def drawing_json(size, strokes, seed):
    rng = random.Random(seed)
    out = []
    for i in range(strokes):
        pts = [[rng.uniform(0.08, 0.92) * size, rng.uniform(0.08, 0.92) * size] for _ in range(4)]
        out.append({"id": i + 1, "beziers": [pts], "width": rng.choice([2.0, 3.0, 4.0, 6.0])})
    return {"format": "linesplat-drawing", "version": 1, "width": size, "height": size, "strokes": out}


def multipart(file_bytes, options):
    b = "----linesplat" + uuid.uuid4().hex
    parts = []
    parts.append(
        f'--{b}\r\nContent-Disposition: form-data; name="file"; filename="d.png"\r\n'
        f"Content-Type: image/png\r\n\r\n".encode() + file_bytes + b"\r\n"
    )
    parts.append(
        f'--{b}\r\nContent-Disposition: form-data; name="options"\r\n'
        f"Content-Type: application/json\r\n\r\n{json.dumps(options)}\r\n".encode()
    )
    body = b"".join(parts) + f"--{b}--\r\n".encode()
    return body, f"multipart/form-data; boundary={b}"


def pct(xs, p):
    if not xs:
        return float("nan")
    xs = sorted(xs)
    k = min(len(xs) - 1, max(0, int(round(p / 100.0 * (len(xs) - 1)))))
    return xs[k]


class Server:
    def __init__(self, binary, data_dir, workers, log_path, database_url=None):
        self.log = open(log_path, "w")
        extra = ["--database-url", database_url] if database_url else []
        self.proc = subprocess.Popen(
            [binary, "serve", "--addr", "127.0.0.1:0", "--data-dir", data_dir,
             "--workers", str(workers)] + extra,
            stdout=subprocess.PIPE, stderr=self.log, text=True,
        )
        line = self.proc.stdout.readline().strip()
        prefix = "linesplat: listening on http://"
        if not line.startswith(prefix):
            raise SystemExit(f"server did not start: {line!r}")
        host, port = line[len(prefix):].rsplit(":", 1)
        assert host == "127.0.0.1", host
        self.port = int(port)

    def conn(self, timeout=120):
        return http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)

    def status_kb(self, field):
        try:
            with open(f"/proc/{self.proc.pid}/status") as f:
                for line in f:
                    if line.startswith(field + ":"):
                        return int(line.split()[1])
        except OSError:
            pass
        return 0

    def stop(self):
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        self.log.close()


def submit(srv, png, options, prefer_wait=None):
    body, ctype = multipart(png, options)
    c = srv.conn()
    headers = {"Content-Type": ctype}
    if prefer_wait:
        headers["Prefer"] = f"wait={prefer_wait}"
    t = time.perf_counter()
    c.request("POST", "/v1/jobs", body=body, headers=headers)
    r = c.getresponse()
    data = r.read()
    dt = time.perf_counter() - t
    c.close()
    if r.status not in (200, 202):
        raise RuntimeError(f"submit: {r.status} {data[:300]!r}")
    return json.loads(data), dt


def get_job(conn, job_id):
    conn.request("GET", f"/v1/jobs/{job_id}")
    r = conn.getresponse()
    return r.status, r.read()


def wait_done(srv, job_id, deadline):
    c = srv.conn()
    while time.time() < deadline:
        st, data = get_job(c, job_id)
        j = json.loads(data)
        if j["status"] in ("succeeded", "failed", "canceled"):
            c.close()
            return j
        time.sleep(0.01)
    c.close()
    raise RuntimeError(f"job {job_id} did not finish in time")


def listen(srv, job_id, result, deadline):
    """One SSE listener: counts events until `done` (or the deadline), and the event ids it
    missed: the log's ids run 1, 2, ... per job, and a listener that starts without
    Last-Event-ID is replayed all of them, so every id up to the last it saw must arrive."""
    n = 0
    got_done = False
    ids = set()
    try:
        c = srv.conn(timeout=max(1.0, deadline - time.time()))
        c.request("GET", f"/v1/jobs/{job_id}/events", headers={"Accept": "text/event-stream"})
        r = c.getresponse()
        if r.status != 200:
            result.append((0, False, f"status {r.status}", 0))
            return
        while time.time() < deadline:
            line = r.readline()
            if not line:
                break
            if line.startswith(b"id:"):
                ids.add(int(line[3:].strip()))
            if line.startswith(b"event:"):
                n += 1
                if line.strip() == b"event: done":
                    got_done = True
                    break
        c.close()
        result.append((n, got_done, None, (max(ids) - len(ids)) if ids else 0))
    except Exception as e:  # a listener failing is reported, not fatal
        result.append((n, got_done, repr(e), (max(ids) - len(ids)) if ids else 0))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bin", default="target/release/linesplat")
    ap.add_argument("--jobs", type=int, default=50)
    ap.add_argument("--listeners", type=int, default=200)
    ap.add_argument("--distinct", type=int, default=10)
    ap.add_argument("--compare", type=int, default=6)
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--strokes", type=int, default=15)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--iterations", type=int, default=None,
                    help="iteration cap per stage (default: the mode's schedule)")
    ap.add_argument("--max-seconds", type=float, default=1200)
    ap.add_argument("--nodes", type=int, default=1, help="servers on one database (needs --database-url if > 1)")
    ap.add_argument("--database-url", default=None, help="postgres://... (an empty database)")
    a = ap.parse_args()
    if a.nodes < 1 or a.nodes > 8 or (a.nodes > 1 and not a.database_url):
        raise SystemExit("--nodes: 1 to 8; more than one needs --database-url postgres://...")
    if not (1 <= a.jobs <= 500 and 0 <= a.listeners <= 2000 and a.compare <= a.distinct):
        raise SystemExit("bounds: 1 <= jobs <= 500, listeners <= 2000, compare <= distinct")
    start_all = time.time()
    deadline = start_all + a.max_seconds
    tmp = tempfile.mkdtemp(prefix="linesplat-load-")
    print(f"# workdir {tmp}; machine: {os.cpu_count()} CPUs (shared with other work)")

    # 1. Drawings.
    pngs = []
    for i in range(a.distinct):
        jp = os.path.join(tmp, f"d{i}.json")
        pp = os.path.join(tmp, f"d{i}.png")
        with open(jp, "w") as f:
            json.dump(drawing_json(a.size, a.strokes, 1000 + i), f)
        subprocess.run([a.bin, "render", jp, "-o", pp], check=True, capture_output=True)
        with open(pp, "rb") as f:
            pngs.append(f.read())
    opts = lambda i: dict({"seed": i}, **({"iterations": a.iterations} if a.iterations is not None else {}))

    def run_cli(i):
        pp = os.path.join(tmp, f"d{i}.png")
        cmd = [a.bin, "vectorize", pp, "-o", os.path.join(tmp, f"cli{i}.svg"),
               "--json", os.path.join(tmp, f"cli{i}.json"), "--seed", str(i)]
        if a.iterations is not None:
            cmd += ["--iterations", str(a.iterations)]
        t = time.perf_counter()
        p = subprocess.run(cmd, check=True, capture_output=True, text=True)
        wall = time.perf_counter() - t
        # The summary line ends with the command's own time (read, decode, fit, write).
        inproc = float(p.stderr.strip().splitlines()[-1].rsplit(",", 1)[1].split()[0])
        with open(os.path.join(tmp, f"cli{i}.json")) as f:
            strokes = len(json.load(f)["strokes"])
        return wall, inproc, strokes

    srvs = [Server(a.bin, os.path.join(tmp, "data"), a.workers, os.path.join(tmp, f"server{n}.log"),
                   a.database_url) for n in range(a.nodes)]
    srv = srvs[0]
    try:
        # 2 + 3. CLI and service, one drawing at a time, interleaved (CLI i, service i, ...)
        # so that drift in the machine's load hits both alike; same drawings and seeds.
        cli, cli_inproc, svc, svc_fit, ratios = [], [], [], [], []
        same = 0
        for i in range(a.compare):
            wall, inproc, strokes = run_cli(i)
            t = time.perf_counter()
            j, _ = submit(srv, pngs[i], opts(i))
            j = wait_done(srv, j["id"], deadline)
            svc.append(time.perf_counter() - t)
            cli.append(wall)
            cli_inproc.append(inproc)
            svc_fit.append(j["metrics"]["seconds"])
            ratios.append(svc[-1] / inproc)
            same += int(j["metrics"]["strokes"] == strokes)
        if a.compare:
            print(f"cli: {a.compare} drawings, mean {statistics.mean(cli):.3f} s per drawing wall "
                f"({statistics.mean(cli_inproc):.3f} s inside the process, as its summary line says)")
            over_wall = sum(svc) / sum(cli) - 1.0
            over_in = sum(svc) / sum(cli_inproc) - 1.0
            print(f"service: same drawings one at a time, mean {statistics.mean(svc):.3f} s submit->done "
                f"(pipeline {statistics.mean(svc_fit):.3f} s); overhead over the CLI: "
                f"{over_in * 100:+.1f} % of the sums against its in-process time "
                f"(median per drawing {(statistics.median(ratios) - 1) * 100:+.1f} %), "
                f"{over_wall * 100:+.1f} % against its wall time; "
                f"same stroke count as the CLI: {same}/{a.compare}")

        # 4. Load.
        ids = [None] * a.jobs
        sub_lat = [0.0] * a.jobs
        errors = []
        barrier = threading.Barrier(a.jobs)

        def do_submit(k):
            try:
                barrier.wait(timeout=60)
                j, dt = submit(srvs[k % a.nodes], pngs[k % a.distinct], opts(1000 + k))
                ids[k] = j["id"]
                sub_lat[k] = dt
            except Exception as e:
                errors.append(repr(e))

        t0 = time.time()
        threads = [threading.Thread(target=do_submit, args=(k,)) for k in range(a.jobs)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        accepted = [i for i in ids if i]
        print(f"submitted {len(accepted)}/{a.jobs} concurrently in {time.time() - t0:.2f} s; "
              f"submit latency p50 {pct(sub_lat, 50) * 1000:.1f} ms, p99 {pct(sub_lat, 99) * 1000:.1f} ms"
              + (f"; errors: {errors[:3]}" if errors else ""))
        if not accepted:
            raise SystemExit("nothing accepted")

        results = []
        listeners = [threading.Thread(target=listen, args=(srvs[k % a.nodes], accepted[k % len(accepted)], results, deadline))
                     for k in range(a.listeners)]
        for t in listeners:
            t.start()

        lat = []
        rss_peak_seen = 0
        finished = {}
        pcs = [x.conn() for x in srvs]
        rng = random.Random(7)
        while time.time() < deadline and len(finished) < len(accepted):
            jid = rng.choice(accepted)
            pc = pcs[len(lat) % a.nodes]
            t = time.perf_counter()
            st, data = get_job(pc, jid)
            lat.append(time.perf_counter() - t)
            if st == 200:
                j = json.loads(data)
                if j["status"] in ("succeeded", "failed", "canceled") and jid not in finished:
                    finished[jid] = (time.time(), j["status"])
            # Check the unfinished ones now and then, so the end time is exact.
            if len(lat) % 20 == 0:
                for jid2 in accepted:
                    if jid2 not in finished:
                        st, data = get_job(pc, jid2)
                        if st == 200:
                            j = json.loads(data)
                            if j["status"] in ("succeeded", "failed", "canceled"):
                                finished[jid2] = (time.time(), j["status"])
            rss_peak_seen = max(rss_peak_seen, sum(x.status_kb("VmRSS") for x in srvs))
            time.sleep(0.02)
        for pc in pcs:
            pc.close()
        t_end = max((v[0] for v in finished.values()), default=time.time())
        for t in listeners:
            t.join(timeout=max(1.0, deadline - time.time()))
        hwm = sum(x.status_kb("VmHWM") for x in srvs)
        wall = t_end - t0
        ok = sum(1 for v in finished.values() if v[1] == "succeeded")
        print(f"load: {len(finished)}/{len(accepted)} jobs ended ({ok} succeeded) in {wall:.1f} s -> "
              f"{len(finished) / wall * 60:.1f} jobs/min with {a.nodes} node(s) x {a.workers} workers")
        print(f"GET /v1/jobs/{{id}} under load: {len(lat)} requests, p50 {pct(lat, 50) * 1000:.2f} ms, "
              f"p99 {pct(lat, 99) * 1000:.2f} ms, max {max(lat) * 1000:.2f} ms")
        done = sum(1 for r in results if r[1])
        evs = sum(r[0] for r in results)
        errs = [r[2] for r in results if r[2]]
        lost = sum(r[3] for r in results)
        print(f"SSE: {a.listeners} listeners, {done} saw done, {evs} events received, {lost} lost"
              + (f", errors: {errs[:3]}" if errs else ""))
        print(f"server peak RSS (VmHWM): {hwm / 1024:.1f} MiB (highest sampled VmRSS {rss_peak_seen / 1024:.1f} MiB)")
    finally:
        for x in srvs:
            x.stop()
    print(f"# total {time.time() - start_all:.1f} s")


if __name__ == "__main__":
    main()
