'use strict';
// The explorer app: everything comes from this server (no network beyond it).

const CONFIG = JSON.parse(document.getElementById('config').textContent);
const ATTRIBUTES = ['a1 pixels', 'a2 surface', 'a3 silhouette', 'a4 contrast', 'a5 normals', 'a6 form', 'a7 terminals', 'a8 entropy'];
const SVG = 'http://www.w3.org/2000/svg';
const TURN_STEP = 30;
const state = { gallery: null, selected: 0, turn: 0, timer: null, brushes: new Map(), records: new Map() };
const $ = (id) => document.getElementById(id);
const specs = new Map(CONFIG.space.params.map((p) => [p.name, p]));

function node(tag, attrs = {}, ...children) {
  const e = tag.startsWith('svg:') ? document.createElementNS(SVG, tag.slice(4)) : document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === 'text') e.textContent = v; else e.setAttribute(k, v);
  }
  for (const c of children) e.append(c);
  return e;
}

async function fetchJson(url, options) {
  const response = await fetch(url, options);
  const body = await response.json();
  if (!response.ok) throw new Error(body.error || String(response.status));
  return body;
}

async function record(id) {
  if (!state.records.has(id)) state.records.set(id, await fetchJson(`/api/galleries/${id}`));
  return state.records.get(id);
}

/// A value as the panel shows it: numbers to about a hundredth of their range.
function formatValue(name, value) {
  const spec = specs.get(name);
  if (typeof value === 'number' && spec && spec.decimals !== undefined) return value.toFixed(spec.decimals);
  return String(value);
}

function thumbUrl(gallery, sample, size, extra = '') {
  return `/api/galleries/${gallery.id}/samples/${sample}.png?size=${size}${extra}`;
}

function thumb(gallery, sample, size) {
  const img = node('img', { class: 'thumb', 'data-sample': sample, width: size, height: size, alt: `sample ${sample}` });
  img.src = thumbUrl(gallery, sample, size);
  img.addEventListener('click', () => select(sample));
  return img;
}

async function openGallery(id, sample, push) {
  const gallery = await record(id);
  state.gallery = gallery;
  state.brushes.clear();
  if (push) history.pushState(null, '', `?g=${id}&s=${sample}`);
  document.title = `thumbgal explore · gallery ${id}`;
  await renderCrumbs(gallery);
  renderRing(gallery);
  renderRows(gallery);
  renderParcoords(gallery);
  renderInfluence(gallery);
  select(Math.min(sample, gallery.samples - 1), false);
}

/// The server draws the plot as the static report does; a gallery without parameters has none.
function renderInfluence(gallery) {
  const has = Array.isArray(gallery.influence) && gallery.influence.length > 0;
  $('influence').hidden = !has;
  if (has) $('influence-plot').src = `/api/galleries/${gallery.id}/influence.svg`;
  else $('influence-plot').removeAttribute('src');
}

async function renderCrumbs(gallery) {
  const chain = [gallery];
  while (chain[0].parent !== null) {
    try { chain.unshift(await record(chain[0].parent)); } catch (e) { break; }
  }
  const crumbs = $('crumbs');
  crumbs.replaceChildren();
  chain.forEach((g, i) => {
    if (i > 0) crumbs.append(' › ');
    const label = g.parent === null ? `gallery ${g.id}` : `gallery ${g.id} (around ${g.parent}:${g.around}, spread ${g.spread})`;
    const a = node('a', { href: `?g=${g.id}&s=0`, 'data-gallery': g.id, class: g === gallery ? 'current' : '', text: label });
    a.addEventListener('click', (event) => { event.preventDefault(); openGallery(g.id, 0, true); });
    crumbs.append(a);
  });
}

function renderRing(gallery) {
  const ring = $('ring');
  const layout = gallery.layout;
  const scale = Math.min(1, 720 / layout.width);
  ring.style.width = `${layout.width}px`;
  ring.style.height = `${layout.height}px`;
  ring.style.transform = `scale(${scale})`;
  $('ring-frame').style.height = `${layout.height * scale}px`;
  ring.replaceChildren();
  const place = (sample, rect) => {
    const img = thumb(gallery, sample, rect.width);
    img.style.left = `${rect.x}px`;
    img.style.top = `${rect.y}px`;
    ring.append(img);
  };
  place(0, layout.center);
  for (const slot of layout.ring) place(slot.sample, slot.rect);
}

function renderRows(gallery) {
  const rows = $('rows');
  rows.replaceChildren();
  gallery.clusters.forEach((c, k) => {
    const row = node('div', { class: 'row', 'data-cluster': k }, node('span', { class: 'label', text: `cluster ${k} (${c.size})` }));
    for (const m of c.members.slice(0, 8)) row.append(thumb(gallery, m, CONFIG.row_thumbnail));
    rows.append(row);
  });
}

function sampleValue(gallery, sample, name) {
  return gallery.sample_params[sample].params[name];
}

function select(sample, updateUrl = true) {
  const gallery = state.gallery;
  state.selected = sample;
  state.turn = 0;
  if (updateUrl) history.replaceState(null, '', `?g=${gallery.id}&s=${sample}`);
  for (const img of document.querySelectorAll('img.thumb')) img.classList.toggle('selected', Number(img.dataset.sample) === sample);
  const entry = gallery.sample_params[sample];
  $('selected').hidden = false;
  $('sel-title').textContent = `Sample ${sample} · cluster ${entry.cluster} · ${entry.start_shape}`;
  const table = $('sel-params');
  table.replaceChildren();
  for (const [name, value] of Object.entries(entry.params)) {
    table.append(node('tr', { 'data-name': name }, node('td', { text: name }), node('td', { class: 'value', text: formatValue(name, value) })));
  }
  $('glb').href = `/api/galleries/${gallery.id}/samples/${sample}.glb`;
  $('more-samples').value = $('more-samples').value || CONFIG.default_samples;
  showTurn();
  renderChart(gallery.sample_attributes[sample]);
  setSliders(entry);
  highlightParcoords();
}

function showTurn() {
  const g = state.gallery;
  const azimuth = g.best_view.azimuth + TURN_STEP * state.turn;
  $('turntable').src = thumbUrl(g, state.selected, 256, `&azimuth=${azimuth}&elevation=${g.best_view.elevation}`);
}

function renderChart(values) {
  const chart = $('chart');
  chart.replaceChildren();
  values.forEach((v, j) => {
    const y = 6 + j * 17;
    chart.append(node('svg:text', { x: 0, y: y + 11, text: ATTRIBUTES[j] }));
    chart.append(node('svg:rect', { x: 90, y, width: 200, height: 13, fill: '#eee' }));
    chart.append(node('svg:rect', { x: 90, y, width: Math.max(0, Math.min(1, v)) * 200, height: 13, fill: '#1f77b4', 'data-attribute': j }));
    chart.append(node('svg:text', { x: 296, y: y + 11, text: v.toFixed(3) }));
  });
}

// ---------------------------------------------------------------------------------------
// Parameters: one slider or choice each, a live render of the setting, pins.

const controls = new Map();

function buildSliders() {
  const box = $('sliders');
  if (!CONFIG.editable) {
    $('editor').hidden = true;
    return;
  }
  const add = (name, input, shown) => {
    const pin = node('input', { type: 'checkbox', 'data-pin': name, title: 'pin this value' });
    box.append(node('div', { class: 'param' }, node('span', { text: name }), input, shown, node('label', {}, pin, ' pin')));
    controls.set(name, { input, shown, pin });
    input.addEventListener('input', () => { shown.textContent = display(name, input.value); scheduleLive(); });
  };
  for (const p of CONFIG.space.params) {
    let input;
    if (p.kind === 'enum') {
      input = node('select', { 'data-param': p.name });
      for (const v of p.values) input.append(node('option', { value: String(v), text: String(v) }));
    } else {
      const step = p.kind === 'integer' ? 1 : (p.max - p.min) / 200;
      input = node('input', { type: 'range', min: p.min, max: p.max, step, 'data-param': p.name });
    }
    add(p.name, input, node('output', {}));
  }
  if (CONFIG.space.start_shapes.length > 1) {
    const input = node('select', { 'data-param': 'start' });
    for (const s of CONFIG.space.start_shapes) input.append(node('option', { value: s, text: s }));
    add('start', input, node('output', {}));
  }
}

function display(name, text) {
  const spec = specs.get(name);
  return spec && spec.kind !== 'enum' ? formatValue(name, Number(text)) : text;
}

function setSliders(entry) {
  for (const [name, c] of controls) {
    const value = name === 'start' ? entry.start_shape : entry.params[name];
    if (value === undefined) continue;
    c.input.value = String(value);
    c.shown.textContent = display(name, c.input.value);
  }
  scheduleLive();
}

let liveTimer = null;
function scheduleLive() {
  if (!CONFIG.editable) return;
  clearTimeout(liveTimer);
  liveTimer = setTimeout(() => {
    const query = new URLSearchParams();
    for (const [name, c] of controls) query.set(name, c.input.value);
    query.set('size', 256);
    const live = $('live');
    live.dataset.state = 'loading';
    // A new src aborts the previous request; the server then skips it.
    live.src = `/api/render.png?${query}`;
  }, 120);
}

function pins() {
  const out = {};
  for (const [name, c] of controls) if (name !== 'start' && c.pin.checked) out[name] = c.input.value;
  return out;
}

async function moreLikeThis() {
  const button = $('more');
  button.disabled = true;
  $('more-error').textContent = '';
  try {
    const body = { parent: state.gallery.id, around: state.selected, spread: Number($('spread').value), samples: Number($('more-samples').value), pins: pins() };
    const created = await fetchJson('/api/galleries', { method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(body) });
    state.records.set(created.id, created);
    await openGallery(created.id, 0, true);
  } catch (e) {
    $('more-error').textContent = e.message;
  } finally {
    button.disabled = false;
  }
}

// ---------------------------------------------------------------------------------------
// Parallel coordinates of every sample; brushing an axis filters the thumbnails.

const PC = { left: 40, right: 20, top: 24, bottom: 20 };

function axes(gallery) {
  const list = [];
  for (const name of gallery.param_names) {
    const spec = specs.get(name);
    if (spec && spec.kind === 'enum') {
      const values = spec.values.map(String);
      list.push({ name, value: (s) => values.length > 1 ? values.indexOf(String(sampleValue(gallery, s, name))) / (values.length - 1) : 0.5 });
    } else if (spec) {
      list.push({ name, value: (s) => spec.max > spec.min ? (sampleValue(gallery, s, name) - spec.min) / (spec.max - spec.min) : 0.5 });
    }
  }
  ATTRIBUTES.forEach((label, j) => list.push({ name: label.split(' ')[0], value: (s) => gallery.sample_attributes[s][j] }));
  return list;
}

function renderParcoords(gallery) {
  const svg = $('parcoords');
  svg.replaceChildren();
  const width = Number(svg.getAttribute('width'));
  const height = Number(svg.getAttribute('height'));
  const list = axes(gallery);
  const x = (i) => PC.left + (list.length > 1 ? i * (width - PC.left - PC.right) / (list.length - 1) : 0);
  const y = (v) => PC.top + (1 - v) * (height - PC.top - PC.bottom);
  state.axes = list;
  state.lines = [];
  for (let s = 0; s < gallery.samples; s++) {
    const points = list.map((a, i) => `${x(i)},${y(Math.max(0, Math.min(1, a.value(s))))}`).join(' ');
    const line = node('svg:polyline', { class: 'line', points, 'data-sample': s });
    svg.append(line);
    state.lines.push(line);
  }
  list.forEach((a, i) => {
    const g = node('svg:g', { class: 'axis', 'data-axis': a.name });
    g.append(node('svg:line', { x1: x(i), x2: x(i), y1: y(1), y2: y(0) }));
    g.append(node('svg:text', { x: x(i) - 12, y: 14, text: a.name.slice(0, 10) }));
    const brush = node('svg:rect', { class: 'brush', x: x(i) - 6, width: 12, y: 0, height: 0, visibility: 'hidden' });
    const hit = node('svg:rect', { class: 'hit', x: x(i) - 10, width: 20, y: y(1), height: y(0) - y(1) });
    g.append(brush, hit);
    svg.append(g);
    let from = null;
    const value = (event) => {
      const box = svg.getBoundingClientRect();
      return Math.max(0, Math.min(1, 1 - (event.clientY - box.top - PC.top) / (height - PC.top - PC.bottom)));
    };
    hit.addEventListener('mousedown', (event) => { from = value(event); event.preventDefault(); });
    window.addEventListener('mousemove', (event) => { if (from !== null) setBrush(i, from, value(event), brush, y); });
    window.addEventListener('mouseup', () => { from = null; });
    hit.addEventListener('dblclick', () => { state.brushes.delete(i); brush.setAttribute('visibility', 'hidden'); applyFilter(); });
  });
  applyFilter();
}

function setBrush(axis, a, b, brush, y) {
  const [lo, hi] = [Math.min(a, b), Math.max(a, b)];
  state.brushes.set(axis, [lo, hi]);
  brush.setAttribute('y', y(hi));
  brush.setAttribute('height', Math.max(1, y(lo) - y(hi)));
  brush.setAttribute('visibility', 'visible');
  applyFilter();
}

function kept(sample) {
  for (const [axis, [lo, hi]] of state.brushes) {
    const v = state.axes[axis].value(sample);
    if (v < lo || v > hi) return false;
  }
  return true;
}

function applyFilter() {
  const gallery = state.gallery;
  let count = 0;
  state.lines.forEach((line, s) => {
    const k = kept(s);
    count += k ? 1 : 0;
    line.classList.toggle('out', !k);
  });
  for (const img of document.querySelectorAll('img.thumb')) img.classList.toggle('dim', !kept(Number(img.dataset.sample)));
  $('filter-count').textContent = `(${count} of ${gallery.samples} shown)`;
  $('filter-count').dataset.kept = count;
}

function highlightParcoords() {
  (state.lines || []).forEach((line, s) => line.classList.toggle('sel', s === state.selected));
  const line = state.lines && state.lines[state.selected];
  if (line) line.parentNode.append(line);
}

// ---------------------------------------------------------------------------------------
// Progress of the server's work. The first gallery is computed after the server starts: the
// stream opens with its current step, and the page shows it once its record arrives.

function listen() {
  const source = new EventSource('/api/events');
  source.addEventListener('progress', (event) => {
    const e = JSON.parse(event.data);
    const bar = $('bar');
    const text = $('progress-text');
    if (e.stage !== undefined) { bar.max = Math.max(1, e.total); bar.value = 0; text.textContent = `gallery: ${e.stage}`; }
    if (e.done !== undefined) bar.value = e.done;
    if (e.ready !== undefined) { bar.value = bar.max; text.textContent = `gallery ${e.ready} ready`; }
    if (e.cancelled) { bar.value = 0; text.textContent = `gallery request ${e.request} cancelled: a newer one replaced it`; }
    if (e.error !== undefined) { bar.value = 0; text.textContent = e.error; }
  });
}

function fromUrl() {
  const query = new URLSearchParams(location.search);
  return [Number(query.get('g') || 0), Number(query.get('s') || 0)];
}

function start() {
  $('source').textContent = CONFIG.source;
  $('more').disabled = !CONFIG.editable;
  $('spread').addEventListener('input', () => { $('spread-value').textContent = $('spread').value; });
  $('more').addEventListener('click', moreLikeThis);
  $('turn-left').addEventListener('click', () => { state.turn -= 1; showTurn(); });
  $('turn-right').addEventListener('click', () => { state.turn += 1; showTurn(); });
  $('turn-play').addEventListener('click', () => {
    if (state.timer) { clearInterval(state.timer); state.timer = null; return; }
    state.timer = setInterval(() => { state.turn += 1; showTurn(); }, 700);
  });
  $('live').addEventListener('load', () => { $('live').dataset.state = 'ready'; });
  $('live').addEventListener('error', () => { $('live').dataset.state = 'error'; });
  buildSliders();
  listen();
  window.addEventListener('popstate', () => { const [g, s] = fromUrl(); openGallery(g, s, false); });
  const [g, s] = fromUrl();
  openGallery(g, s, false).catch((e) => { $('progress-text').textContent = e.message; });
}

start();
