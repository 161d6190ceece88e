// `pairlift view` in a real browser: Debian's chromium, driven by playwright-core, headless and
// offline. Run by tests/browser/run.sh, which starts the server and sets PAIRLIFT_URL.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { mkdirSync, mkdtempSync, rmSync, writeFileSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { join } from 'node:path';
import { chromium } from 'playwright-core';
import { colourStats, decodePng } from './png.mjs';

const BASE = process.env.PAIRLIFT_URL;
const SHOTS = process.env.SHOTS_DIR || join(tmpdir(), 'pairlift-shots');
const CHROMIUM = process.env.CHROMIUM || '/usr/bin/chromium';
const RESTART_STEPS = 1000;

// Counts the 3D canvas's pixels of each person's colour and of anything but the background.
const canvasPixels = () => {
  const c = document.getElementById('view3d');
  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
  let blue = 0, orange = 0, drawn = 0;
  for (let k = 0; k < d.length; k += 4) {
    const [r, g, b] = [d[k], d[k + 1], d[k + 2]];
    if (b > r + 40 && b > g + 10) blue++;
    if (r > g + 40 && r > b + 60) orange++;
    if (Math.max(r, g, b) - Math.min(r, g, b) > 30) drawn++;
  }
  return { blue, orange, drawn, total: d.length / 4 };
};

async function shot(page, name) {
  mkdirSync(SHOTS, { recursive: true });
  const png = await page.screenshot({ fullPage: false });
  writeFileSync(join(SHOTS, name), png);
  const stats = colourStats(decodePng(png));
  assert.ok(stats.distinct > 100 && stats.topShare < 0.9, `${name} looks blank: ${JSON.stringify(stats)}`);
  return stats;
}

test('pairlift view: render, play, pick a chain and a sample, restart, see samples arrive', async () => {
  assert.ok(BASE, 'PAIRLIFT_URL is not set: run tests/browser/run.sh');
  const profile = mkdtempSync(join(tmpdir(), 'pairlift-chromium-'));
  const context = await chromium.launchPersistentContext(profile, {
    executablePath: CHROMIUM,
    headless: true,
    viewport: { width: 1360, height: 820 },
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
      '--disable-background-networking', '--disable-component-update', '--disable-sync'],
  });
  try {
    const page = context.pages()[0] || await context.newPage();
    const problems = [];
    page.on('pageerror', (e) => problems.push(`page error: ${e.message}`));
    page.on('console', (m) => { if (m.type() === 'error') problems.push(`console: ${m.text()}`); });
    page.on('requestfailed', (r) => problems.push(`request failed: ${r.url()}`));

    await page.goto(BASE);
    await page.waitForFunction(() => document.body.dataset.ready === '1' && Number(document.body.dataset.drawn) > 0);
    const px = await page.evaluate(canvasPixels);
    assert.ok(px.blue > 500 && px.orange > 500, `both persons drawn in their colours: ${JSON.stringify(px)}`);
    assert.ok(px.drawn / px.total > 0.01, `the canvas has drawn pixels: ${JSON.stringify(px)}`);

    // Fig. 11: the three nearest annotations, nearest first.
    await page.waitForFunction(() => [...document.querySelectorAll('#nearest figure')].every((f) => f.dataset.di));
    const di = await page.$$eval('#nearest figure', (fs) => fs.map((f) => Number(f.dataset.di)));
    assert.equal(di.length, 3);
    assert.ok(di[0] <= di[1] && di[1] <= di[2], `d_I ascending: ${di}`);
    assert.match(await page.textContent('#st-prior'), /^-?\d/);

    // Play, then pause.
    const i0 = await page.evaluate(() => window.pairliftViewer.state.i);
    const d0 = await page.evaluate(() => window.pairliftViewer.state.drawn);
    await page.click('#play');
    await page.waitForTimeout(1500);
    await page.click('#play');
    const played = await page.evaluate(() => ({ i: window.pairliftViewer.state.i, drawn: window.pairliftViewer.state.drawn, playing: window.pairliftViewer.state.playing }));
    assert.ok(played.i > i0 + 10 && played.drawn > d0 + 10 && !played.playing, `playback advanced: ${JSON.stringify(played)}`);

    // The chain picker, then a sample picked with the scrubber.
    await page.selectOption('#chain', '1');
    await page.waitForFunction(() => {
      const v = window.pairliftViewer;
      return v.state.chain === 1 && v.current().samples.length > 0 && v.current().samples.length === v.current().total;
    });
    const picked = await page.evaluate(() => {
      const s = document.getElementById('scrub');
      s.value = String(Math.floor(Number(s.max) * 0.6));
      s.dispatchEvent(new Event('input', { bubbles: true }));
      const v = window.pairliftViewer;
      return v.current().samples[v.state.i];
    });
    assert.equal(await page.textContent('#st-step'), String(picked.step));
    await page.waitForFunction((row) => window.pairliftViewer.state.nearest && window.pairliftViewer.state.nearest.row === row, picked.row);
    await shot(page, 'viewer.png');

    // Restart from it: new samples must arrive in more than one piece while it runs.
    await page.evaluate(() => {
      window.__seen = [];
      const el = document.getElementById('restart-status');
      new MutationObserver(() => window.__seen.push([el.dataset.status, Number(el.dataset.samples)]))
        .observe(el, { attributes: true, attributeFilter: ['data-samples', 'data-status'] });
    });
    await page.fill('#restart-steps', String(RESTART_STEPS));
    await page.click('#restart');
    await page.waitForFunction(() => Number(document.getElementById('restart-status').dataset.samples) > 0);
    const mid = await page.evaluate(canvasPixels);
    assert.ok(mid.blue > 500 && mid.orange > 500, `the restart's samples are drawn: ${JSON.stringify(mid)}`);
    await page.waitForFunction(() => document.getElementById('restart-status').dataset.status === 'complete', null, { timeout: 120000 });
    const seen = await page.evaluate(() => window.__seen);
    const counts = [...new Set(seen.filter(([, n]) => n > 0).map(([, n]) => n))];
    assert.ok(counts.length >= 2, `samples arrived while the restart ran: ${JSON.stringify(seen)}`);
    assert.equal(counts[counts.length - 1], RESTART_STEPS);
    const view = await page.evaluate(() => ({ src: window.pairliftViewer.state.src, n: window.pairliftViewer.current().samples.length }));
    assert.ok(view.src > 0 && view.n === RESTART_STEPS, `the page shows the restart: ${JSON.stringify(view)}`);
    await page.waitForFunction(() => [...document.querySelectorAll('#nearest figure')].every((f) => f.dataset.di));
    await page.waitForFunction(() => /complete/.test(document.getElementById('source').selectedOptions[0].textContent));
    await shot(page, 'viewer-restart.png');

    // The restart is saved as a run folder that names its parent.
    const run = await (await fetch(new URL('api/run', BASE))).json();
    const r = run.sources.find((s) => s.id === view.src);
    assert.ok(r, 'the restart is listed');
    assert.equal(r.status, 'complete');
    assert.equal(r.samples, RESTART_STEPS);
    assert.deepEqual([r.parent.source, r.parent.row, r.parent.chain, r.parent.step], [0, picked.row, 1, picked.step]);
    assert.match(await page.$eval('#source', (s) => s.selectedOptions[0].textContent), /restart \d{3} \u2190 run, chain 1/);

    assert.deepEqual(problems, [], 'no page errors, console errors or failed requests');
  } finally {
    await context.close();
    rmSync(profile, { recursive: true, force: true });
  }
});
