// The studio page: upload a drawing, watch its fit, inspect and edit the strokes, and
// continue fitting. Every string from a user or the server goes into the page as text
// (textContent, attributes), never as markup; previews and downloads are images of blobs.

import * as api from './api.js';
import { Editor, pathData, meanOpacity } from './drawing.js';

const $ = (id) => document.getElementById(id);
const SVG_NS = 'http://www.w3.org/2000/svg';

const state = {
  jobId: null,
  job: null,
  input: null, // the job's input image (Blob)
  inputName: 'drawing',
  inputUrl: null,
  previewUrl: null,
  stream: null,
  editor: null,
  selected: null,
  chosen: null, // the file chosen for a new job
  cursor: null,
  thumbs: [],
};

// ---- messages --------------------------------------------------------------------------

// Shows `text` in the message box (an error, unless `info`); empty hides it.
function say(text, info) {
  const m = $('message');
  m.textContent = text;
  m.hidden = !text;
  m.classList.toggle('info', Boolean(info));
}

function fail(e) {
  say(e instanceof api.ApiError ? e.message : `Something went wrong: ${e && e.message ? e.message : e}`);
}

function setStatus(status) {
  $('job-status').textContent = status;
  const running = status === 'queued' || status === 'running';
  $('cancel').disabled = !running;
}

// ---- token -----------------------------------------------------------------------------

function askToken() {
  const d = $('token-dialog');
  $('token').value = api.token();
  if (!d.open) {
    d.showModal();
  }
}

api.hooks.unauthorized = askToken;
$('token-button').addEventListener('click', askToken);
$('token-form').addEventListener('submit', () => {
  api.setToken($('token').value.trim());
  refreshJobs();
});

// ---- upload ----------------------------------------------------------------------------

function choose(file) {
  state.chosen = file || null;
  $('file-name').textContent = file ? `${file.name} (${file.size} bytes)` : '';
}

$('file').addEventListener('change', (e) => choose(e.target.files[0]));
const drop = $('drop');
drop.addEventListener('dragover', (e) => {
  e.preventDefault();
  drop.classList.add('over');
});
drop.addEventListener('dragleave', () => drop.classList.remove('over'));
drop.addEventListener('drop', (e) => {
  e.preventDefault();
  drop.classList.remove('over');
  if (e.dataTransfer.files.length > 0) {
    choose(e.dataTransfer.files[0]);
  }
});

// Whether the server takes `file` as a clip (a video, or an animation of more than one frame),
// whose outputs are the clip and its animated SVG rather than the drawing formats. Sniffed from
// the bytes as the server does: an MP4/MOV `ftyp` box or a WebM header; a GIF with more than
// one graphic control block; an APNG's `acTL` chunk; an animated WebP's `ANIM` chunk.
async function isClip(file) {
  const b = new Uint8Array(await file.arrayBuffer());
  const ascii = (at, text) => [...text].every((c, i) => b[at + i] === c.charCodeAt(0));
  const find = (text, from) => {
    for (let i = from || 0; i + text.length <= b.length; i += 1) {
      if (ascii(i, text)) {
        return i;
      }
    }
    return -1;
  };
  if (ascii(4, 'ftyp') || (b[0] === 0x1a && b[1] === 0x45 && b[2] === 0xdf && b[3] === 0xa3)) {
    return true;
  }
  if (ascii(0, 'GIF8')) {
    let frames = 0;
    for (let i = 0; i + 2 < b.length && frames < 2; i += 1) {
      if (b[i] === 0x21 && b[i + 1] === 0xf9 && b[i + 2] === 0x04) {
        frames += 1;
      }
    }
    return frames > 1;
  }
  if (b[0] === 0x89 && ascii(1, 'PNG')) {
    const idat = find('IDAT');
    const actl = find('acTL');
    return actl >= 0 && (idat < 0 || actl < idat);
  }
  if (ascii(0, 'RIFF') && ascii(8, 'WEBP')) {
    return find('ANIM', 12) >= 0;
  }
  return false;
}

function formOptions() {
  const o = { mode: $('mode').value };
  const it = $('iterations').value.trim();
  if (it) {
    o.iterations = Number(it);
  }
  const tl = $('time-limit').value.trim();
  if (tl) {
    o.time_limit = Number(tl);
  }
  o.outputs = ['json'];
  if ($('out-svg').checked) {
    o.outputs.push('svg');
  }
  if ($('out-brush').checked) {
    o.outputs.push('brush');
  }
  return o;
}

$('upload').addEventListener('submit', async (e) => {
  e.preventDefault();
  if (!state.chosen) {
    say('Choose a drawing first.');
    return;
  }
  say('');
  $('submit').disabled = true;
  try {
    const opts = formOptions();
    if (await isClip(state.chosen)) {
      // A clip stores its clip JSON and animated SVG (the server's defaults).
      delete opts.outputs;
    }
    const job = await api.submit(state.chosen, state.chosen.name, opts);
    state.input = state.chosen;
    state.inputName = state.chosen.name;
    await openJob(job.id, true);
    refreshJobs();
  } catch (err) {
    fail(err);
  } finally {
    $('submit').disabled = false;
  }
});

// ---- one job ---------------------------------------------------------------------------

function clearView() {
  say('');
  if (state.stream) {
    state.stream.stop();
    state.stream = null;
  }
  state.editor = null;
  state.selected = null;
  setPreview(null);
  $('result').replaceChildren();
  $('strokes').replaceChildren();
  $('stroke-count').textContent = '';
  $('selected').hidden = true;
  $('progress').value = 0;
  $('progress-text').textContent = '';
  for (const b of document.querySelectorAll('[data-download]')) {
    b.disabled = true;
  }
  $('continue').disabled = true;
  updateUndo();
}

function setInput(blob) {
  if (state.inputUrl) {
    URL.revokeObjectURL(state.inputUrl);
  }
  state.inputUrl = blob ? URL.createObjectURL(blob) : null;
  const img = $('input-img');
  if (state.inputUrl) {
    img.src = state.inputUrl;
  } else {
    img.removeAttribute('src');
  }
}

function setPreview(svgText) {
  if (state.previewUrl) {
    URL.revokeObjectURL(state.previewUrl);
    state.previewUrl = null;
  }
  const img = $('preview-img');
  if (svgText) {
    // Without its paper rectangle, so the input shows through between the strokes.
    const doc = new DOMParser().parseFromString(svgText, 'image/svg+xml');
    const paper = doc.getElementById('paper');
    if (paper) {
      paper.remove();
    }
    const text = new XMLSerializer().serializeToString(doc);
    state.previewUrl = URL.createObjectURL(new Blob([text], { type: 'image/svg+xml' }));
    img.src = state.previewUrl;
    img.hidden = false;
  } else {
    img.removeAttribute('src');
    img.hidden = true;
  }
}

// Opens job `id`: its input, then its live fit or its result. `haveInput` when the page
// already holds the input (just uploaded).
async function openJob(id, haveInput) {
  clearView();
  state.jobId = id;
  $('job-id').textContent = id;
  if (location.hash !== `#job=${id}`) {
    history.replaceState(null, '', `#job=${id}`);
  }
  if (!haveInput) {
    state.input = await api.blob(`/v1/jobs/${id}/input`);
    state.inputName = `${id}-input`;
  }
  setInput(state.input);
  const job = await api.json(`/v1/jobs/${id}`);
  state.job = job;
  setStatus(job.status);
  setStage(job);
  if (job.status === 'succeeded') {
    await loadResult(job);
  } else if (job.status === 'queued' || job.status === 'running') {
    followJob(id);
  } else {
    showEnd(job);
  }
}

function showEnd(job) {
  if (job.status === 'failed' && job.error) {
    say(`The job failed: ${job.error.detail || job.error.code}.`);
  } else if (job.status === 'canceled') {
    say('The job was canceled.');
  }
}

function setStage(job) {
  const box = $('stage');
  if (job.input && job.input.width && job.input.height) {
    box.style.aspectRatio = `${job.input.width} / ${job.input.height}`;
    $('result').setAttribute('viewBox', `0 0 ${job.input.width} ${job.input.height}`);
  }
}

function followJob(id) {
  state.stream = api.follow(
    id,
    (kind, data) => {
      if (id !== state.jobId) {
        return;
      }
      if (kind === 'client-error') {
        say(data);
        return;
      }
      let v = null;
      try {
        v = JSON.parse(data);
      } catch (_) {
        return;
      }
      if (kind === 'status' && v.status) {
        setStatus(v.status);
      } else if (kind === 'progress') {
        showProgress(v);
      } else if (kind === 'preview' && typeof v.svg === 'string') {
        setPreview(v.svg);
        $('stroke-count').textContent = `(${v.strokes} in the preview)`;
      } else if (kind === 'error' && v.detail) {
        say(`The job failed: ${v.detail}.`);
      }
    },
    async () => {
      if (id !== state.jobId) {
        return;
      }
      try {
        const job = await api.json(`/v1/jobs/${id}`);
        state.job = job;
        setStatus(job.status);
        if (job.status === 'succeeded') {
          await loadResult(job);
        } else {
          showEnd(job);
        }
        refreshJobs();
      } catch (e) {
        fail(e);
      }
    },
  );
}

function showProgress(p) {
  const total = p.iterations || 0;
  const bar = $('progress');
  bar.max = total > 0 ? total : 1;
  bar.value = total > 0 ? Math.min(p.iteration || 0, total) : 0;
  if (p.stage === 'waiting') {
    $('progress-text').textContent = 'waiting for memory held by running jobs';
    return;
  }
  if (typeof p.frames === 'number') {
    // A clip: `iteration` counts frames.
    const worst = typeof p.worst_psnr === 'number' ? ` · worst ${p.worst_psnr.toFixed(1)} dB` : '';
    $('progress-text').textContent = `${p.stage} frame ${p.frame + 1}/${p.frames} · ${p.keyframes} keyframes · ${p.strokes} strokes${worst}`;
    return;
  }
  const loss = typeof p.loss === 'number' ? p.loss.toExponential(3) : '–';
  $('progress-text').textContent = `${p.stage} ${p.iteration}/${total} · loss ${loss} · ${p.strokes} strokes`;
}

$('cancel').addEventListener('click', async () => {
  if (!state.jobId) {
    return;
  }
  try {
    await api.request(`/v1/jobs/${state.jobId}/cancel`, { method: 'POST' });
  } catch (e) {
    fail(e);
  }
});

$('show-input').addEventListener('change', (e) => {
  $('input-img').hidden = !e.target.checked;
});
$('opacity').addEventListener('input', (e) => {
  const o = String(Number(e.target.value) / 100);
  $('preview-img').style.opacity = o;
  $('result').style.opacity = o;
});

// ---- result: inspect and edit ----------------------------------------------------------

async function loadResult(job) {
  const stored = (job.links && job.links.results) || {};
  for (const b of document.querySelectorAll('[data-download]')) {
    b.disabled = !(b.dataset.download in stored);
  }
  if (job.kind === 'clip') {
    // A clip: its animated SVG plays over the input; the strokes of a clip are edited with
    // `linesplat video --init`, not here.
    if ('svg' in stored) {
      setPreview(await (await api.request(stored.svg)).text());
    }
    const bar = $('progress');
    bar.max = 1;
    bar.value = 1;
    const m = job.metrics || {};
    const psnr = typeof m.psnr === 'number' ? ` · mean PSNR ${m.psnr.toFixed(2)} dB` : '';
    $('progress-text').textContent = `done · ${job.input.frames} frames · ${m.strokes} strokes${psnr}`;
    say(`A clip of ${job.input.frames} frames: its animated SVG plays here. Download the clip (JSON) or the SVG; `
      + 'each frame\'s drawing is at result?format=json&frame=N. Clips are edited with linesplat video --init.', true);
    return;
  }
  if (!('json' in stored)) {
    // A job submitted elsewhere without the JSON output: shown, not editable.
    if ('svg' in stored) {
      setPreview(await (await api.request(stored.svg)).text());
    }
    say('This job stored no JSON result: its strokes can be viewed but not edited. Retry it from the jobs list to edit.');
    return;
  }
  const d = await api.json(`/v1/jobs/${job.id}/result?format=json`);
  state.editor = new Editor(d);
  setPreview(null);
  const bar = $('progress');
  bar.max = 1;
  bar.value = 1;
  const psnr = job.metrics && typeof job.metrics.psnr === 'number' ? ` · PSNR ${job.metrics.psnr.toFixed(2)} dB` : '';
  $('progress-text').textContent = `done${psnr}`;
  $('continue').disabled = false;
  redraw();
}

function redraw() {
  const ed = state.editor;
  const svg = $('result');
  svg.replaceChildren();
  if (!ed) {
    return;
  }
  const d = ed.drawing;
  svg.setAttribute('viewBox', `0 0 ${d.width} ${d.height}`);
  // Strokes in blue over the (faded) input, so misfits show; the downloads keep the ink.
  const ink = '#1d4ed8';
  for (const s of d.strokes) {
    const p = document.createElementNS(SVG_NS, 'path');
    p.setAttribute('d', pathData(s));
    p.setAttribute('fill', 'none');
    p.setAttribute('stroke', ink);
    p.setAttribute('stroke-opacity', String(meanOpacity(s)));
    p.setAttribute('stroke-width', String(Math.max(s.width, 0.5)));
    p.setAttribute('stroke-linecap', 'round');
    p.setAttribute('stroke-linejoin', 'round');
    p.dataset.strokeId = String(s.id);
    if (s.id === state.selected) {
      p.classList.add('selected');
    }
    p.addEventListener('click', () => select(s.id));
    // Keyboard: Tab reaches each stroke, Enter or Space selects it.
    p.setAttribute('tabindex', '0');
    p.setAttribute('role', 'button');
    p.setAttribute('aria-label', `stroke ${s.id}`);
    p.addEventListener('keydown', (e) => {
      if (e.key === 'Enter' || e.key === ' ') {
        e.preventDefault();
        select(s.id);
      }
    });
    svg.appendChild(p);
  }
  const sel = ed.stroke(state.selected);
  if (sel) {
    drawHandles(svg, sel);
  } else {
    state.selected = null;
  }
  $('stroke-count').textContent = `(${d.strokes.length})`;
  listStrokes();
  showSelected();
  updateUndo();
}

function drawHandles(svg, s) {
  const pts = Editor.points(s);
  const r = Math.max(2, Math.max(svg.viewBox.baseVal.width, svg.viewBox.baseVal.height) / 150);
  for (let i = 0; i + 1 < pts.length; i += 1) {
    if (i % 3 === 1 || i % 3 === 2) {
      const anchor = i % 3 === 1 ? pts[i - 1] : pts[i + 1];
      const l = document.createElementNS(SVG_NS, 'line');
      l.setAttribute('x1', String(anchor[0]));
      l.setAttribute('y1', String(anchor[1]));
      l.setAttribute('x2', String(pts[i][0]));
      l.setAttribute('y2', String(pts[i][1]));
      svg.appendChild(l);
    }
  }
  pts.forEach((q, k) => {
    const c = document.createElementNS(SVG_NS, 'circle');
    c.setAttribute('cx', String(q[0]));
    c.setAttribute('cy', String(q[1]));
    c.setAttribute('r', String(k % 3 === 0 ? r : r * 0.75));
    c.setAttribute('stroke-width', String(r / 3));
    c.dataset.controlPoint = String(k);
    c.addEventListener('pointerdown', (e) => startDrag(e, s.id, k));
    // Keyboard: arrows move a focused point by 1 px (10 with Shift), frozen where it goes.
    c.setAttribute('tabindex', '0');
    c.setAttribute('aria-label', `control point ${k} of stroke ${s.id}`);
    c.addEventListener('keydown', (e) => nudge(e, s.id, k));
    svg.appendChild(c);
  });
}

function nudge(e, id, k) {
  const step = e.shiftKey ? 10 : 1;
  const by = { ArrowLeft: [-step, 0], ArrowRight: [step, 0], ArrowUp: [0, -step], ArrowDown: [0, step] }[e.key];
  if (!by) {
    return;
  }
  e.preventDefault();
  e.stopPropagation();
  const ed = state.editor;
  const q = Editor.points(ed.stroke(id))[k];
  if (ed.movePoint(id, k, q[0] + by[0], q[1] + by[1], true)) {
    redraw();
    const again = $('result').querySelector(`circle[data-control-point="${k}"]`);
    if (again) {
      again.focus();
    }
  }
}

function startDrag(e, id, k) {
  e.preventDefault();
  const svg = $('result');
  const circle = e.target;
  circle.setPointerCapture(e.pointerId);
  const ed = state.editor;
  ed.edit(() => true); // one undo step for the whole drag
  const toDrawing = (ev) => {
    const pt = svg.createSVGPoint();
    pt.x = ev.clientX;
    pt.y = ev.clientY;
    return pt.matrixTransform(svg.getScreenCTM().inverse());
  };
  const move = (ev) => {
    const p = toDrawing(ev);
    ed.movePoint(id, k, p.x, p.y, false);
    circle.setAttribute('cx', String(p.x));
    circle.setAttribute('cy', String(p.y));
    const path = svg.querySelector(`path[data-stroke-id="${id}"]`);
    if (path) {
      path.setAttribute('d', pathData(ed.stroke(id)));
    }
  };
  const up = (ev) => {
    move(ev);
    circle.removeEventListener('pointermove', move);
    circle.removeEventListener('pointerup', up);
    redraw();
  };
  circle.addEventListener('pointermove', move);
  circle.addEventListener('pointerup', up);
}

function listStrokes() {
  const ul = $('strokes');
  ul.replaceChildren();
  const ed = state.editor;
  if (!ed) {
    return;
  }
  const f = $('filter').value.trim();
  for (const s of ed.drawing.strokes) {
    if (f && !String(s.id).includes(f)) {
      continue;
    }
    const li = document.createElement('li');
    const b = document.createElement('button');
    b.type = 'button';
    b.dataset.listStroke = String(s.id);
    const frozen = s.freeze && s.freeze.stroke ? ' · frozen' : '';
    b.textContent = `#${s.id} · ${s.beziers.length} seg · ${s.width.toFixed(2)} px${frozen}`;
    if (s.id === state.selected) {
      b.classList.add('selected');
    }
    b.addEventListener('click', () => select(s.id));
    li.appendChild(b);
    ul.appendChild(li);
  }
}

$('filter').addEventListener('input', listStrokes);

function select(id) {
  state.selected = state.selected === id ? null : id;
  redraw();
}

function showSelected() {
  const ed = state.editor;
  const s = ed && ed.stroke(state.selected);
  $('selected').hidden = !s;
  if (!s) {
    return;
  }
  $('sel-id').textContent = `#${s.id}`;
  const dl = $('sel-info');
  dl.replaceChildren();
  const poly = Array.isArray(s.width_poly) && s.width_poly.length > 1
    ? s.width_poly.map((c) => c.toFixed(3)).join(', ')
    : 'constant';
  const tex = s.texture || { rows: 1, cols: 1 };
  const rows = [
    ['segments', String(s.beziers.length)],
    ['mean width', `${s.width.toFixed(3)} px`],
    ['width polynomial', poly],
    ['texture', `${tex.rows}×${tex.cols}, opacity ${meanOpacity(s).toFixed(2)}`],
    ['closed', s.closed ? 'yes' : 'no'],
    ['frozen points', ((s.freeze && s.freeze.control_points) || []).join(', ') || 'none'],
  ];
  for (const [k, v] of rows) {
    const dt = document.createElement('dt');
    dt.textContent = k;
    const dd = document.createElement('dd');
    dd.textContent = v;
    dl.append(dt, dd);
  }
  $('sel-width').value = s.width.toFixed(2);
  for (const c of document.querySelectorAll('[data-freeze]')) {
    c.checked = Boolean(s.freeze && s.freeze[c.dataset.freeze]);
  }
}

$('sel-width').addEventListener('change', (e) => {
  if (state.editor && state.editor.setWidth(state.selected, Number(e.target.value))) {
    redraw();
  }
});
for (const c of document.querySelectorAll('[data-freeze]')) {
  c.addEventListener('change', () => {
    if (state.editor && state.editor.setFreeze(state.selected, c.dataset.freeze, c.checked)) {
      redraw();
    }
  });
}

function deleteSelected() {
  if (state.editor && state.selected !== null && state.editor.deleteStroke(state.selected)) {
    state.selected = null;
    redraw();
  }
}

$('delete').addEventListener('click', deleteSelected);

function updateUndo() {
  const ed = state.editor;
  $('undo').disabled = !ed || ed.undoStack.length === 0;
  $('redo').disabled = !ed || ed.redoStack.length === 0;
}

$('undo').addEventListener('click', () => state.editor && state.editor.undo() && redraw());
$('redo').addEventListener('click', () => state.editor && state.editor.redo() && redraw());

document.addEventListener('keydown', (e) => {
  const typing = e.target instanceof HTMLInputElement || e.target instanceof HTMLSelectElement;
  if (typing) {
    return;
  }
  if ((e.key === 'Delete' || e.key === 'Backspace') && state.selected !== null) {
    e.preventDefault();
    deleteSelected();
  } else if ((e.ctrlKey || e.metaKey) && e.key.toLowerCase() === 'z') {
    e.preventDefault();
    if (state.editor && (e.shiftKey ? state.editor.redo() : state.editor.undo())) {
      redraw();
    }
  } else if (e.key === 'Escape' && state.selected !== null) {
    select(state.selected);
  }
});

// "Continue fitting": a resume job from the edited drawing and its freezes.
$('continue').addEventListener('click', async () => {
  const ed = state.editor;
  if (!ed || !state.input) {
    return;
  }
  say('');
  $('continue').disabled = true;
  const opts = formOptions();
  const prev = (state.job && state.job.options) || {};
  if (prev.mode) {
    opts.mode = prev.mode;
  }
  try {
    const job = await api.submit(state.input, state.inputName, opts, ed.drawing);
    await openJob(job.id, true);
    refreshJobs();
  } catch (e) {
    fail(e);
    $('continue').disabled = false;
  }
});

for (const b of document.querySelectorAll('[data-download]')) {
  b.addEventListener('click', async () => {
    const f = b.dataset.download;
    try {
      const blob = await api.blob(`/v1/jobs/${state.jobId}/result?format=${f}`);
      const a = document.createElement('a');
      a.href = URL.createObjectURL(blob);
      a.download = `${state.jobId}.${{ brush: 'brush.png', clip: 'clip.json' }[f] || f}`;
      document.body.appendChild(a);
      a.click();
      a.remove();
      setTimeout(() => URL.revokeObjectURL(a.href), 10000);
    } catch (e) {
      fail(e);
    }
  });
}

// ---- jobs panel ------------------------------------------------------------------------

async function refreshJobs(more) {
  try {
    const q = more && state.cursor ? `&cursor=${encodeURIComponent(state.cursor)}` : '';
    const page = await api.json(`/v1/jobs?limit=20${q}`);
    const ul = $('jobs');
    if (!more) {
      ul.replaceChildren();
      for (const u of state.thumbs) {
        URL.revokeObjectURL(u);
      }
      state.thumbs = [];
    }
    for (const job of page.jobs) {
      ul.appendChild(jobItem(job));
    }
    state.cursor = page.next_cursor || null;
    $('jobs-more').hidden = !state.cursor;
  } catch (e) {
    if (!(e instanceof api.ApiError && e.status === 401)) {
      fail(e);
    }
  }
}

function jobItem(job) {
  const li = document.createElement('li');
  li.dataset.job = job.id;
  const img = document.createElement('img');
  img.alt = '';
  li.appendChild(img);
  if (job.status === 'succeeded' && job.links.results.svg) {
    api.blob(job.links.results.svg).then((b) => {
      const u = URL.createObjectURL(b);
      state.thumbs.push(u);
      img.src = u;
    }).catch(() => {});
  }
  const box = document.createElement('div');
  const title = document.createElement('div');
  const kind = job.kind === 'clip' ? `clip of ${job.input.frames} frames · ` : '';
  title.textContent = `${kind}${job.status} · ${job.created_at.replace('T', ' ').slice(0, 19)}`;
  const acts = document.createElement('div');
  acts.className = 'job-actions';
  const button = (label, fn) => {
    const b = document.createElement('button');
    b.type = 'button';
    b.textContent = label;
    b.addEventListener('click', async () => {
      try {
        await fn();
      } catch (e) {
        fail(e);
      }
    });
    acts.appendChild(b);
  };
  button('Open', () => openJob(job.id, false));
  // A clip of several parts cannot be sent again from here (the page holds one file).
  const clip = job.kind === 'clip';
  const retry = clip && job.input.parts > 1 ? null : async () => {
    const input = await api.blob(`/v1/jobs/${job.id}/input`);
    const o = job.options || {};
    const opts = {};
    for (const k of ['mode', 'iterations', 'time_limit', 'seed', 'width_degree', 'full_resolution', 'relayout_every', 'outputs', 'fps']) {
      if (o[k] !== undefined && o[k] !== null) {
        opts[k] = o[k];
      }
    }
    // An image job keeps the JSON the page edits; a clip job has none.
    if (!clip && Array.isArray(opts.outputs) && !opts.outputs.includes('json')) {
      opts.outputs.push('json');
    }
    const fresh = await api.submit(input, `${job.id}-input`, opts);
    state.input = input;
    state.inputName = `${job.id}-input`;
    await openJob(fresh.id, true);
    refreshJobs();
  };
  if (retry) {
    button('Retry', retry);
  }
  button('Delete', async () => {
    await api.request(`/v1/jobs/${job.id}`, { method: 'DELETE' });
    if (state.jobId === job.id) {
      clearView();
      setInput(null);
      state.jobId = null;
      $('job-id').textContent = 'none';
      setStatus('idle');
      history.replaceState(null, '', location.pathname);
    }
    refreshJobs();
  });
  box.append(title, acts);
  li.appendChild(box);
  return li;
}

$('jobs-refresh').addEventListener('click', () => refreshJobs());
$('jobs-more').addEventListener('click', () => refreshJobs(true));

// ---- start -----------------------------------------------------------------------------

const m = /^#job=([0-9a-f-]{36})$/.exec(location.hash);
if (m) {
  openJob(m[1], false).catch(fail);
}
refreshJobs();
