// The service's API as the page uses it: requests with the API token, problems (RFC 9457)
// turned into readable messages, and the event stream of a job read with fetch, so that it can
// carry the token (EventSource cannot) and resume after `Last-Event-ID`.

const TOKEN_KEY = 'linesplat.token';

export class ApiError extends Error {
  constructor(status, problem, retryAfter) {
    super(readable(status, problem, retryAfter));
    this.status = status;
    this.problem = problem;
  }
}

// A message a person can read for a problem response.
function readable(status, problem, retryAfter) {
  const lead = {
    400: 'The request was not understood',
    401: 'This server needs a valid API token',
    404: 'Not found',
    409: 'Not possible in this state',
    413: 'The file is too large for this server',
    415: 'This kind of file is not accepted: send a PNG, JPEG, WebP, BMP, TIFF or GIF image, or a clip (an animated GIF, PNG or WebP, or an MP4, WebM or MOV video)',
    422: 'The server could not use this input',
    429: 'Too many requests',
    503: 'The server is busy or stopping',
  }[status] || `The server answered ${status}`;
  let text = lead;
  if (problem && typeof problem.detail === 'string' && problem.detail) {
    text += `: ${problem.detail}`;
  }
  if (retryAfter) {
    text += ` (try again in ${retryAfter} s)`;
  }
  return text + '.';
}

export function token() {
  return sessionStorage.getItem(TOKEN_KEY) || '';
}

export function setToken(t) {
  if (t) {
    sessionStorage.setItem(TOKEN_KEY, t);
  } else {
    sessionStorage.removeItem(TOKEN_KEY);
  }
}

// Called on a 401 so the page can ask for a token; set by the page.
export const hooks = { unauthorized: () => {} };

function headers(extra) {
  const h = new Headers(extra || {});
  const t = token();
  if (t) {
    h.set('Authorization', `Bearer ${t}`);
  }
  return h;
}

// fetch with the token; a problem response becomes an ApiError.
export async function request(path, init) {
  const opts = Object.assign({}, init || {});
  opts.headers = headers(opts.headers);
  const r = await fetch(path, opts);
  if (!r.ok && r.status !== 304) {
    let problem = null;
    try {
      problem = await r.json();
    } catch (_) {
      problem = null;
    }
    if (r.status === 401) {
      hooks.unauthorized();
    }
    throw new ApiError(r.status, problem, r.headers.get('Retry-After'));
  }
  return r;
}

export async function json(path, init) {
  return (await request(path, init)).json();
}

export async function blob(path) {
  return (await request(path)).blob();
}

// Submits a job: `file` a Blob, `options` an object, `init` an optional drawing object.
export async function submit(file, name, options, init) {
  const form = new FormData();
  form.append('file', file, name || 'drawing');
  form.append('options', JSON.stringify(options));
  if (init) {
    form.append('init', new Blob([JSON.stringify(init)], { type: 'application/json' }), 'init.json');
  }
  return json('/v1/jobs', { method: 'POST', body: form });
}

// Follows a job's events: `on(kind, data, id)` for each; resumes after a dropped connection
// with Last-Event-ID until a `done` event arrives or `stop()` is called.
export function follow(jobId, on, onDone) {
  let last = 0;
  let stopped = false;
  let controller = null;
  const run = async () => {
    while (!stopped) {
      controller = new AbortController();
      try {
        const h = last > 0 ? { 'Last-Event-ID': String(last) } : {};
        const r = await request(`/v1/jobs/${jobId}/events`, { headers: h, signal: controller.signal });
        const reader = r.body.pipeThrough(new TextDecoderStream()).getReader();
        let buf = '';
        for (;;) {
          const { value, done } = await reader.read();
          if (done) {
            break;
          }
          buf += value;
          let cut;
          while ((cut = buf.indexOf('\n\n')) >= 0) {
            const block = buf.slice(0, cut);
            buf = buf.slice(cut + 2);
            const ev = parseEvent(block);
            if (!ev) {
              continue;
            }
            if (ev.id) {
              last = Math.max(last, Number(ev.id) || 0);
            }
            on(ev.kind, ev.data, ev.id);
            if (ev.kind === 'done') {
              stopped = true;
              onDone();
              return;
            }
          }
        }
      } catch (e) {
        if (stopped) {
          return;
        }
        if (e instanceof ApiError && e.status !== 503) {
          on('client-error', e.message);
          return;
        }
      }
      if (!stopped) {
        await new Promise((res) => setTimeout(res, 1000));
      }
    }
  };
  run();
  return {
    stop() {
      stopped = true;
      if (controller) {
        controller.abort();
      }
    },
  };
}

function parseEvent(block) {
  let kind = 'message';
  let id = null;
  const data = [];
  for (const line of block.split('\n')) {
    if (line.startsWith(':')) {
      continue;
    }
    const at = line.indexOf(':');
    const field = at < 0 ? line : line.slice(0, at);
    let value = at < 0 ? '' : line.slice(at + 1);
    if (value.startsWith(' ')) {
      value = value.slice(1);
    }
    if (field === 'event') {
      kind = value;
    } else if (field === 'data') {
      data.push(value);
    } else if (field === 'id') {
      id = value;
    }
  }
  if (data.length === 0) {
    return null;
  }
  return { kind, id, data: data.join('\n') };
}
