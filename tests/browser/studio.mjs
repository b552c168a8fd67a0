// The studio page end to end in headless Chromium (run by tests/service/studio.rs, which
// starts the server and sets STUDIO_URL, STUDIO_EXAMPLE, STUDIO_SHOTS, STUDIO_CHROMIUM,
// STUDIO_TMP, STUDIO_LARGE, STUDIO_CLIP (an animated GIF of 3 frames), and for a second server with an API key STUDIO_KEYED_URL and STUDIO_TOKEN). Each check throws with what it saw; the last line says all passed.

import { chromium } from 'playwright-core';
import { writeFileSync } from 'node:fs';
import { join } from 'node:path';

const env = (k) => {
  const v = process.env[k];
  if (!v) {
    throw new Error(`${k} is not set`);
  }
  return v;
};
const url = env('STUDIO_URL');
const example = env('STUDIO_EXAMPLE');
const shots = env('STUDIO_SHOTS');
const tmp = env('STUDIO_TMP');

function check(ok, what) {
  if (!ok) {
    throw new Error(`check failed: ${what}`);
  }
  console.log(`ok: ${what}`);
}

const browser = await chromium.launch({
  executablePath: env('STUDIO_CHROMIUM'),
  args: ['--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
    '--disable-background-networking', '--disable-component-update', '--disable-sync'],
});
const errors = [];
const expected = []; // console errors of responses the test asks for (the 415)
try {
  const page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  page.on('console', (m) => {
    if (m.type() === 'error') {
      errors.push(m.text());
    }
  });
  page.on('pageerror', (e) => errors.push(`page error: ${e.message}`));
  await page.addInitScript(() => {
    window.__csp = [];
    document.addEventListener('securitypolicyviolation', (e) => {
      window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`);
    });
  });
  await page.goto(url);
  const status = page.locator('[data-job-status]');
  const jobId = async () => (await page.locator('#job-id').textContent()).trim();
  const waitDone = async (previous) => {
    await page.waitForFunction((prev) => {
      const id = document.getElementById('job-id').textContent.trim();
      return id !== prev && id !== 'none'
        && document.querySelector('[data-job-status]').textContent === 'succeeded'
        && document.querySelectorAll('#result path[data-stroke-id]').length > 0;
    }, previous, { timeout: 150000 });
  };
  const strokeIds = async () => page.$$eval('#result path[data-stroke-id]',
    (ps) => ps.map((p) => Number(p.dataset.strokeId)));
  const resultJson = async (id) => page.evaluate(async (jid) => {
    const r = await fetch(`/v1/jobs/${jid}/result?format=json`);
    return r.json();
  }, id);

  // 1. Upload the example through the file input; the live fit, then the result.
  await page.setInputFiles('#file', example);
  await page.fill('#iterations', '60');
  await page.click('button[type=submit]');
  await page.waitForFunction(() => document.getElementById('job-id').textContent.trim() !== 'none');
  const first = await jobId();
  await page.waitForFunction(() => {
    const s = document.querySelector('[data-job-status]').textContent;
    return document.getElementById('preview-img').getAttribute('src') || s === 'succeeded';
  }, null, { timeout: 150000 });
  await page.screenshot({ path: join(shots, 'studio-live.png') });
  await waitDone('none');
  check(await status.textContent() === 'succeeded', 'the job reads succeeded in data-job-status');
  const ids = await strokeIds();
  const json1 = await resultJson(first);
  check(ids.length === json1.strokes.length && ids.length >= 2,
    `one data-stroke-id element per result stroke (${ids.length}; the example gives 4 at the default iterations)`);
  // The stroke of most segments (the example's smile), so the screenshot shows its points.
  const longest = json1.strokes.reduce((a, b) => (b.beziers.length > a.beziers.length ? b : a)).id;
  // A real click on the stroke itself (the middle of its box can be paper, as in a ring).
  const at = await page.evaluate((id) => {
    const path = document.querySelector(`#result path[data-stroke-id="${id}"]`);
    const q = path.getPointAtLength(path.getTotalLength() / 2);
    const pt = path.ownerSVGElement.createSVGPoint();
    pt.x = q.x;
    pt.y = q.y;
    const s = pt.matrixTransform(path.getScreenCTM());
    return [s.x, s.y];
  }, longest);
  await page.mouse.click(at[0], at[1]);
  check(await page.locator('#selected').isVisible(), 'a click on a stroke selects it');
  check((await page.locator('#sel-id').textContent()) === `#${longest}`, 'the selection shows the stroke id');
  check(await page.locator('#result circle[data-control-point]').count() >= 4, 'the selected stroke shows its control points');
  await page.screenshot({ path: join(shots, 'studio-inspect.png') });
  // The keyboard: Tab to a stroke and Enter selects it; arrows move a focused point.
  await page.focus(`#result path[data-stroke-id="${ids[0]}"]`);
  await page.keyboard.press('Enter');
  check((await page.locator('#sel-id').textContent()) === `#${ids[0]}`, 'Enter on a focused stroke selects it');
  const cp = () => page.evaluate(() => {
    const c = document.querySelector('#result circle[data-control-point="0"]');
    return [Number(c.getAttribute('cx')), Number(c.getAttribute('cy'))];
  });
  const p0 = await cp();
  await page.focus('#result circle[data-control-point="0"]');
  await page.keyboard.press('ArrowRight');
  await page.keyboard.press('Shift+ArrowDown');
  const p1 = await cp();
  check(Math.abs(p1[0] - p0[0] - 1) < 1e-9 && Math.abs(p1[1] - p0[1] - 10) < 1e-9,
    `arrows move a focused control point (${p0} -> ${p1})`);
  await page.keyboard.press('Control+z');
  await page.keyboard.press('Control+z');
  const p2 = await cp();
  check(Math.abs(p2[0] - p0[0]) < 1e-9 && Math.abs(p2[1] - p0[1]) < 1e-9, 'Ctrl+Z undoes the moves');

  // 2. Delete one stroke and continue fitting: one stroke fewer, the others' ids kept.
  await page.click(`button[data-list-stroke="${ids[1]}"]`);
  check((await page.locator('#sel-id').textContent()) === `#${ids[1]}`, 'the stroke list selects too');
  await page.keyboard.press('Delete');
  check((await strokeIds()).length === ids.length - 1, 'the Delete key removes the stroke from the view');
  await page.keyboard.press('Control+z');
  check((await strokeIds()).length === ids.length, 'Ctrl+Z brings it back');
  await page.keyboard.press('Control+Shift+z');
  check((await strokeIds()).length === ids.length - 1, 'Ctrl+Shift+Z removes it again');
  await page.click('#continue');
  await waitDone(first);
  const second = await jobId();
  const json2 = await resultJson(second);
  const kept = ids.filter((i) => i !== ids[1]).sort((a, b) => a - b);
  const got = json2.strokes.map((s) => s.id).sort((a, b) => a - b);
  check(JSON.stringify(got) === JSON.stringify(kept),
    `the resumed job ends with one stroke fewer and the others' ids (${got} vs ${kept})`);

  // 3. Freeze a stroke, drag one of its control points; the resumed job keeps it there.
  const target = kept[0];
  await page.click(`button[data-list-stroke="${target}"]`);
  await page.check('input[data-freeze="stroke"]');
  const handle = page.locator('#result circle[data-control-point="1"]');
  const box = await handle.boundingBox();
  const cx = box.x + box.width / 2;
  const cy = box.y + box.height / 2;
  await page.mouse.move(cx, cy);
  await page.mouse.down();
  await page.mouse.move(cx + 12, cy + 9, { steps: 4 });
  await page.mouse.up();
  const moved = await page.evaluate(() => {
    const c = document.querySelector('#result circle[data-control-point="1"]');
    return [Number(c.getAttribute('cx')), Number(c.getAttribute('cy'))];
  });
  const before = json2.strokes.find((s) => s.id === target).beziers[0][1];
  check(Math.hypot(moved[0] - before[0], moved[1] - before[1]) > 1, `the drag moved the point (${before} -> ${moved})`);
  await page.click('#continue');
  await waitDone(second);
  const json3 = await resultJson(await jobId());
  const s3 = json3.strokes.find((s) => s.id === target);
  check(Boolean(s3) && s3.freeze.stroke === true, 'the stroke comes back frozen');
  const p = s3.beziers[0][1];
  check(Math.hypot(p[0] - moved[0], p[1] - moved[1]) < 1e-6,
    `the dragged control point is where it was put (${p} vs ${moved})`);
  check(s3.freeze.control_points.includes(1), 'the dragged point is listed frozen');

  // 4. A text file (with markup in its name): the 415 message, and the name shown as text.
  const bad = join(tmp, '<img src=x onerror=alert(1)>.txt');
  writeFileSync(bad, 'not an image\n');
  await page.setInputFiles('#file', bad);
  check(await page.locator('#file-name img').count() === 0
    && (await page.locator('#file-name').textContent()).includes('<img src=x'), 'a file name with markup shows as text');
  expected.push('415');
  await page.click('button[type=submit]');
  await page.waitForFunction(() => !document.getElementById('message').hidden);
  const msg = await page.locator('#message').textContent();
  check(msg.includes('not accepted'), `the 415 shows as a readable message (${msg})`);
  check(!msg.includes('{'), 'the message is not raw JSON');

  // 5. A long fit: live preview and progress, a reload reopens the job and its stream, cancel.
  const large = env('STUDIO_LARGE');
  await page.setInputFiles('#file', large);
  await page.fill('#iterations', '2000');
  await page.fill('#time-limit', '120');
  await page.click('button[type=submit]');
  await page.waitForFunction(() => document.getElementById('progress-text').textContent.includes('geometry')
    && document.getElementById('preview-img').getAttribute('src'), null, { timeout: 60000 });
  const long = await jobId();
  await page.screenshot({ path: join(shots, 'studio-live.png') });
  check(await status.textContent() === 'running', 'the live fit shows its preview and progress while running');
  await page.reload();
  await page.waitForFunction((id) => document.getElementById('job-id').textContent.trim() === id
    && document.getElementById('progress-text').textContent.includes('geometry'), long, { timeout: 60000 });
  check(await status.textContent() === 'running', 'a reload reopens the running job and follows its events again');
  await page.click('#cancel');
  await page.waitForFunction(() => document.querySelector('[data-job-status]').textContent === 'canceled',
    null, { timeout: 60000 });
  check(true, 'Cancel ends the job canceled');

  // 6. The jobs panel: the canceled job deleted from it, the first job retried.
  await page.click('#jobs-refresh');
  await page.waitForSelector(`#jobs li[data-job="${long}"]`);
  const listed = await page.locator('#jobs li').count();
  await page.click(`#jobs li[data-job="${long}"] button:text("Delete")`);
  await page.waitForFunction((id) => !document.querySelector(`#jobs li[data-job="${id}"]`), long);
  check(await page.locator('#jobs li').count() === listed - 1, 'Delete removes a job from the list');
  check(await jobId() === 'none' && await status.textContent() === 'idle', 'deleting the open job clears the view');
  await page.click(`#jobs li[data-job="${first}"] button:text("Retry")`);
  await waitDone('none');
  const retried = await jobId();
  check(retried !== first && (await strokeIds()).length === ids.length,
    'Retry runs the job again with its input and options');
  await page.click(`#jobs li[data-job="${first}"] button:text("Open")`);
  await page.waitForFunction((id) => document.getElementById('job-id').textContent.trim() === id
    && document.querySelectorAll('#result path[data-stroke-id]').length > 0, first);
  check((await strokeIds()).length === ids.length, 'Open shows a finished job again');
  await page.setViewportSize({ width: 820, height: 1180 });
  await page.screenshot({ path: join(shots, 'studio-tablet.png'), fullPage: true });

  // 6b. An animated GIF is a clip: it fits, the animated SVG plays over the input, the clip
  // JSON downloads, and the page says how a clip is edited.
  await page.setViewportSize({ width: 1280, height: 800 });
  await page.setInputFiles('#file', env('STUDIO_CLIP'));
  await page.fill('#iterations', '20');
  await page.fill('#time-limit', '');
  await page.click('button[type=submit]');
  await page.waitForFunction(() => document.querySelector('[data-job-status]').textContent === 'succeeded'
    && document.getElementById('progress-text').textContent.includes('frames'), null, { timeout: 150000 });
  const clipId = await jobId();
  const clipJob = await page.evaluate(async (id) => (await fetch(`/v1/jobs/${id}`)).json(), clipId);
  check(clipJob.kind === 'clip' && clipJob.input.frames === 3, `an animated GIF runs as a clip job (${clipJob.kind}, ${clipJob.input.frames} frames)`);
  const shown = await page.evaluate(async (id) => {
    const img = document.getElementById('preview-img');
    const svg = await (await fetch(`/v1/jobs/${id}/result?format=svg`)).text();
    return !img.hidden && img.complete && img.naturalWidth > 0 && svg.includes('<animate');
  }, clipId);
  check(shown, 'the clip\'s animated SVG shows over its input');
  check((await page.locator('#message').textContent()).includes('linesplat video --init'), 'the page says how a clip is edited');
  check(await page.locator('button[data-download="clip"]').isEnabled()
    && await page.locator('button[data-download="json"]').isDisabled(), 'the clip JSON downloads; there is no drawing JSON');
  const [dl] = await Promise.all([page.waitForEvent('download'), page.click('button[data-download="clip"]')]);
  check(dl.suggestedFilename() === `${clipId}.clip.json`, `the clip downloads as ${dl.suggestedFilename()}`);
  await page.screenshot({ path: join(shots, 'studio-clip.png') });

  // 7. No console errors (but the 415 the test asked for) and no CSP violations.
  const unexpected = errors.filter((e) => !expected.some((code) => e.includes(`status of ${code}`)));
  check(unexpected.length === 0, `no console errors (${unexpected.join(' | ')})`);
  const csp = await page.evaluate(() => window.__csp);
  check(csp.length === 0, `no CSP violations (${csp.join(' | ')})`);
  // 8. A server with API keys: a 401 asks for the token, which is kept for the tab and sent.
  const keyed = process.env.STUDIO_KEYED_URL;
  if (keyed) {
    const kp = await browser.newPage({ viewport: { width: 1024, height: 768 } });
    const kerr = [];
    kp.on('console', (m) => m.type() === 'error' && kerr.push(m.text()));
    kp.on('pageerror', (e) => kerr.push(`page error: ${e.message}`));
    await kp.goto(keyed);
    await kp.waitForSelector('#token-dialog[open]');
    check(true, 'a 401 opens the token prompt');
    await kp.fill('#token', env('STUDIO_TOKEN'));
    await kp.click('#token-form button[type=submit]');
    await kp.setInputFiles('#file', example);
    await kp.fill('#iterations', '10');
    await kp.click('button[type=submit]');
    await kp.waitForFunction(() => document.querySelector('[data-job-status]').textContent === 'succeeded'
      && document.querySelectorAll('#result path[data-stroke-id]').length > 0, null, { timeout: 150000 });
    check(await kp.evaluate(() => sessionStorage.getItem('linesplat.token')) === env('STUDIO_TOKEN'),
      'the token is kept in sessionStorage');
    // The list refreshes after the job view; wait for the job's entry, then count.
    const keyedId = (await kp.locator('#job-id').textContent()).trim();
    await kp.waitForSelector(`#jobs li[data-job="${keyedId}"]`, { timeout: 30000 });
    check(await kp.locator('#jobs li').count() === 1, 'the jobs list shows the key\'s job');
    await kp.evaluate(() => sessionStorage.setItem('linesplat.token', 'ls_wrong_token'));
    await kp.reload();
    await kp.waitForSelector('#token-dialog[open]');
    check(true, 'a wrong token brings the prompt back');
    const other = kerr.filter((e) => !e.includes('status of 401'));
    check(other.length === 0, `no console errors but the 401s (${other.join(' | ')})`);
    await kp.close();
  }
  console.log('studio: all checks passed');
} finally {
  await browser.close();
}
