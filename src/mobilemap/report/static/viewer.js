// mobilemap viewer: the octree of data/cloud.json drawn with three.js (WebGL), level of detail
// by the nodes' size on screen under a point budget, colourings with their legend, the
// trajectory coloured by GNSS quality, and a click that shows a point's covariance as the LAZ
// holds it (data/nodes/<name>.pick.bin) with its ellipsoid drawn.
// Hooks for tests: window.mmViewer (see the end of the file); #mm-pick and #mm-legend carry
// data-* attributes with what they show.
import * as THREE from './three.module.min.js';
import { OrbitControls } from './OrbitControls.js';

const $ = (id) => document.getElementById(id);
const status = (s) => { $('mm-status').textContent = s; };

// viridis at 9 stops: the ramp of every continuous colouring, used by the points and the legend
const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
  [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]];
function ramp(u) {
  if (!(u >= 0)) u = 0; if (u > 1) u = 1;  // NaN -> the low end
  const x = u * (VIRIDIS.length - 1), i = Math.min(Math.floor(x), VIRIDIS.length - 2), f = x - i;
  const a = VIRIDIS[i], b = VIRIDIS[i + 1];
  return [(a[0] + f * (b[0] - a[0])) / 255, (a[1] + f * (b[1] - a[1])) / 255, (a[2] + f * (b[2] - a[2])) / 255];
}
// categories: a fixed palette (tab20), by the category's rank in the legend
const TAB20 = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2', '#7f7f7f',
  '#bcbd22', '#17becf', '#aec7e8', '#ffbb78', '#98df8a', '#ff9896', '#c5b0d5', '#c49c94', '#f7b6d2',
  '#c7c7c7', '#dbdb8d', '#9edae5'];
const OTHER = '#555555';
const hex2rgb = (h) => [parseInt(h.slice(1, 3), 16) / 255, parseInt(h.slice(3, 5), 16) / 255, parseInt(h.slice(5, 7), 16) / 255];
const LAS_CLASSES = { 0: 'never classified', 1: 'unclassified', 2: 'ground', 3: 'low vegetation',
  4: 'medium vegetation', 5: 'high vegetation', 6: 'building', 7: 'low point', 9: 'water', 17: 'bridge deck' };

const S = {
  meta: null, nodes: new Map(), children: new Map(), loaded: new Map(), loading: new Set(),
  picks: new Map(), mode: null, budget: 1500000, size: 2, dirty: true, pickMarker: null,
  lastPick: null, visibleCount: 0, ready: false, error: null,
  // while the camera moves, a budget that adapts to keep frames under ~40 ms; full when it stops
  moving: false, movingBudget: 400000, stopTimer: 0,
};

const view = $('mm-view');
const renderer = new THREE.WebGLRenderer({ antialias: false });
renderer.setPixelRatio(1);
renderer.setClearColor(0x15181d, 1);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const camera = new THREE.PerspectiveCamera(55, 1, 0.1, 1e6);
camera.up.set(0, 0, 1);
const controls = new OrbitControls(camera, renderer.domElement);
controls.screenSpacePanning = true;
controls.addEventListener('change', () => { S.dirty = true; });
controls.addEventListener('start', () => { S.moving = true; clearTimeout(S.stopTimer); });
controls.addEventListener('end', () => {
  clearTimeout(S.stopTimer);
  S.stopTimer = setTimeout(() => { S.moving = false; S.dirty = true; }, 250);
});
const material = new THREE.PointsMaterial({ size: S.size, sizeAttenuation: false, vertexColors: true });
const cloudGroup = new THREE.Group();
scene.add(cloudGroup);
let trajLine = null;

function resize() {
  const w = Math.max(1, view.clientWidth), h = Math.max(1, view.clientHeight);
  renderer.setSize(w, h, true);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  S.dirty = true;
}
window.addEventListener('resize', resize);

function attr(name) { return S.meta.attributes.find((a) => a.name === name); }

// LAS classes in the colours surveyors expect; other codes from the palette
const LAS_COLOURS = { 1: '#9e9e9e', 2: '#a0522d', 3: '#9acd32', 4: '#32cd32', 5: '#006400',
  6: '#d62728', 7: '#ff00ff', 9: '#1f77b4', 17: '#ffbb78' };
function hexOfHsl(h, s, l) {  // h, s, l in 0-1 -> '#rrggbb'
  const f = (n) => { const k = (n + h * 12) % 12, a = s * Math.min(l, 1 - l);
    return Math.round(255 * (l - a * Math.max(-1, Math.min(k - 3, 9 - k, 1)))).toString(16).padStart(2, '0'); };
  return `#${f(0)}${f(8)}${f(4)}`;
}
// the colour of a category: LAS class colours; segments: a hue of their id (golden ratio)
function categoryHex(a, v) {
  if (a.name === 'classification') {
    if (LAS_COLOURS[v]) return LAS_COLOURS[v];
    const k = a.categories.indexOf(v); return k >= 0 && k < TAB20.length ? TAB20[k] : OTHER;
  }
  if (v === 0 || v === 4294967295) return OTHER;  // no segment
  return hexOfHsl((v * 0.6180339887) % 1, 0.7, 0.5);
}
// colour of value v in the current colouring (the legend is drawn with the same function)
function colourOf(a, v) {
  if (a.kind === 'category') return hex2rgb(categoryHex(a, Math.round(v)));
  return ramp((v - a.min) / (a.max - a.min));
}

function colourNode(nd) {
  const a = attr(S.mode), n = nd.n, col = nd.colour;
  const vals = S.mode === 'elevation' ? null : nd.values[S.mode];
  const z0 = S.meta.offset[2];
  for (let i = 0; i < n; i++) {
    const v = vals ? vals[i] : nd.pos[3 * i + 2] + z0;
    const c = colourOf(a, v);
    col[3 * i] = c[0]; col[3 * i + 1] = c[1]; col[3 * i + 2] = c[2];
  }
  nd.geom.attributes.color.needsUpdate = true;
}

async function loadNode(info) {
  S.loading.add(info.name);
  try {
    const r = await fetch(`data/nodes/${info.name}.bin`);
    if (!r.ok) throw new Error(`data/nodes/${info.name}.bin: HTTP ${r.status}`);
    const buf = await r.arrayBuffer();
    const n = info.n, pos = new Float32Array(buf, 0, 3 * n), values = {};
    S.meta.attributes.forEach((a, k) => { values[a.name] = new Float32Array(buf, 4 * (3 * n + k * n), n); });
    const geom = new THREE.BufferGeometry();
    geom.setAttribute('position', new THREE.BufferAttribute(pos, 3));
    const colour = new Float32Array(3 * n);
    geom.setAttribute('color', new THREE.BufferAttribute(colour, 3));
    geom.boundingBox = new THREE.Box3(new THREE.Vector3(...info.lo), new THREE.Vector3(...info.hi));
    geom.boundingSphere = geom.boundingBox.getBoundingSphere(new THREE.Sphere());
    const obj = new THREE.Points(geom, material);
    obj.visible = false;
    const nd = { info, n, pos, values, geom, colour, obj };
    colourNode(nd);
    S.loaded.set(info.name, nd);
    cloudGroup.add(obj);
  } catch (e) {
    S.error = String(e); status(`error: ${e}`);
  } finally {
    S.loading.delete(info.name);
    S.dirty = true;
  }
}

// the nodes to draw: from the root, by decreasing size on screen, inside the view, under budget
function wantedNodes() {
  const frustum = new THREE.Frustum().setFromProjectionMatrix(
    new THREE.Matrix4().multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse));
  const h = renderer.domElement.height, f = h / (2 * Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2));
  const want = [], queue = [...(S.children.get('') || [])];
  let total = 0;
  const box = new THREE.Box3(), centre = new THREE.Vector3();
  const score = (info) => {
    box.min.set(...info.lo); box.max.set(...info.hi);
    if (!frustum.intersectsBox(box)) return -1;
    box.getCenter(centre);
    const r = 0.5 * Math.hypot(info.hi[0] - info.lo[0], info.hi[1] - info.lo[1], info.hi[2] - info.lo[2]);
    const d = Math.max(centre.distanceTo(camera.position) - r, 1e-3);
    return (r * f) / d;
  };
  let q = queue.map((i) => [score(i), i]).filter((x) => x[0] >= 0);
  while (q.length) {
    q.sort((a, b) => b[0] - a[0]);
    const [sc, info] = q.shift();
    if (info.depth > 0 && sc < 40) continue;
    const budget = S.moving ? Math.min(S.budget, S.movingBudget) : S.budget;
    if (total + info.n > budget && want.length) break;
    want.push(info); total += info.n;
    for (const c of S.children.get(info.name) || []) {
      const s = score(c); if (s >= 0) q.push([s, c]);
    }
  }
  return want;
}

function updateLod() {
  const want = wantedNodes(), names = new Set(want.map((i) => i.name));
  let n = 0;
  for (const [name, nd] of S.loaded) {
    nd.obj.visible = names.has(name);
    if (nd.obj.visible) n += nd.n;
  }
  S.visibleCount = n;
  const missing = want.filter((i) => !S.loaded.has(i.name) && !S.loading.has(i.name));
  for (const info of missing.slice(0, Math.max(0, 4 - S.loading.size))) loadNode(info);
  // forget what is far beyond the budget
  if (S.loaded.size > 2 * want.length + 64) {
    for (const [name, nd] of S.loaded) {
      if (!names.has(name) && nd.info.depth > 0) { cloudGroup.remove(nd.obj); nd.geom.dispose(); S.loaded.delete(name); }
      if (S.loaded.size <= want.length + 32) break;
    }
  }
  const m = S.meta;
  const dec = m.n_points < m.n_file ? `, decimated on load from ${m.n_file.toLocaleString('en')} points in the file` : '';
  status(`${n.toLocaleString('en')} of ${m.n_points.toLocaleString('en')} points drawn (${S.loaded.size} of ${m.nodes.length} octree nodes loaded${dec})` +
    (S.loading.size ? ', loading...' : ''));
  S.ready = S.loading.size === 0 && missing.length === 0;
}

function drawLegend() {
  const a = attr(S.mode), el = $('mm-legend');
  el.innerHTML = '';
  el.dataset.mode = a.name; el.dataset.kind = a.kind;
  const title = document.createElement('div');
  title.textContent = `${a.label}${a.unit ? ` [${a.unit}]` : ''}`;
  el.appendChild(title);
  if (a.kind === 'ramp') {
    el.dataset.min = a.min; el.dataset.max = a.max;
    const c = document.createElement('canvas'); c.width = 256; c.height = 1;
    const g = c.getContext('2d'), img = g.createImageData(256, 1);
    for (let i = 0; i < 256; i++) {
      const rgb = ramp(i / 255);
      img.data.set([Math.round(rgb[0] * 255), Math.round(rgb[1] * 255), Math.round(rgb[2] * 255), 255], 4 * i);
    }
    g.putImageData(img, 0, 0);
    el.appendChild(c);
    const ticks = document.createElement('div'); ticks.className = 'mm-ticks';
    const fmt = (v) => (Math.abs(v) >= 100 ? v.toFixed(1) : Math.abs(v) >= 1 ? v.toFixed(3) : v.toPrecision(3));
    for (const u of [0, 0.25, 0.5, 0.75, 1]) {
      const s = document.createElement('span'); s.textContent = fmt(a.min + u * (a.max - a.min)); ticks.appendChild(s);
    }
    el.appendChild(ticks);
    const note = document.createElement('div'); note.className = 'mm-help';
    note.textContent = 'range: 2nd to 98th percentile; values beyond take the end colours';
    el.appendChild(note);
  } else {
    el.dataset.categories = JSON.stringify(a.categories);
    a.categories.forEach((v) => {
      const s = document.createElement('span'); s.className = 'mm-cat';
      s.dataset.value = v; s.dataset.colour = categoryHex(a, v);
      const name = a.name === 'classification' ? `${v} ${LAS_CLASSES[v] || ''}` : `${v}`;
      s.innerHTML = `<span class="mm-swatch" style="background:${s.dataset.colour}"></span>${name}`;
      el.appendChild(s);
    });
  }
}

function setMode(name) {
  S.mode = name; $('mm-colour').value = name;
  for (const nd of S.loaded.values()) colourNode(nd);
  drawLegend(); S.dirty = true;
}

function drawTrajectory() {
  const t = S.meta.trajectory, el = $('mm-traj-legend');
  if (!t) { el.textContent = 'no trajectory product'; return; }
  const n = t.xyz.length / 3, col = new Float32Array(3 * n), rgb = t.classes.map((c) => hex2rgb(c[1]));
  for (let i = 0; i < n; i++) col.set(rgb[t.quality[i]] || [1, 1, 1], 3 * i);
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(new Float32Array(t.xyz), 3));
  g.setAttribute('color', new THREE.BufferAttribute(col, 3));
  trajLine = new THREE.Line(g, new THREE.LineBasicMaterial({ vertexColors: true }));
  scene.add(trajLine);
  el.innerHTML = `trajectory ${t.method}, GNSS quality: ` + t.classes.map((c) =>
    `<span class="mm-cat"><span class="mm-swatch" style="background:${c[1]}"></span>${c[0]}</span>`).join('');
}

// --- picking ------------------------------------------------------------------------------------
const vp = new THREE.Matrix4();
function screenOfLocal(x, y, z) {
  const r = renderer.domElement.getBoundingClientRect(), v = new THREE.Vector4(x, y, z, 1).applyMatrix4(vp);
  if (v.w <= 0) return null;
  return { x: r.left + (v.x / v.w + 1) / 2 * r.width, y: r.top + (1 - v.y / v.w) / 2 * r.height, depth: v.z / v.w };
}
// the drawn point nearest to a click (in pixels; within 1 px of the nearest, the frontmost)
function nearestDrawn(cx, cy, radius = 8) {
  camera.updateMatrixWorld(); vp.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
  const r = renderer.domElement.getBoundingClientRect(), e = vp.elements;
  const px = (cx - r.left) / r.width * 2 - 1, py = 1 - (cy - r.top) / r.height * 2;
  const sx = r.width / 2, sy = r.height / 2;
  let best = null;
  for (const nd of S.loaded.values()) {
    if (!nd.obj.visible) continue;
    const p = nd.pos;
    for (let i = 0; i < nd.n; i++) {
      const x = p[3 * i], y = p[3 * i + 1], z = p[3 * i + 2];
      const w = e[3] * x + e[7] * y + e[11] * z + e[15];
      if (w <= 0) continue;
      const dx = ((e[0] * x + e[4] * y + e[8] * z + e[12]) / w - px) * sx;
      const dy = ((e[1] * x + e[5] * y + e[9] * z + e[13]) / w - py) * sy;
      const d = Math.hypot(dx, dy);
      if (d > radius) continue;
      if (!best || d < best.d - 1 || (d < best.d + 1 && w < best.w)) best = { d, w, node: nd.info.name, i };
    }
  }
  return best;
}

async function pickData(node) {
  if (!S.picks.has(node)) {
    S.picks.set(node, fetch(`data/nodes/${node}.pick.bin`).then((r) => {
      if (!r.ok) throw new Error(`data/nodes/${node}.pick.bin: HTTP ${r.status}`);
      return r.arrayBuffer();
    }));
  }
  return S.picks.get(node);
}

// eigen-decomposition of a symmetric 3 x 3 matrix (Jacobi): [values], [vectors as columns]
function eigSym3(a) {
  const A = a.map((r) => r.slice()), V = [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
  for (let sweep = 0; sweep < 50; sweep++) {
    let off = Math.abs(A[0][1]) + Math.abs(A[0][2]) + Math.abs(A[1][2]);
    if (off < 1e-30) break;
    for (const [p, q] of [[0, 1], [0, 2], [1, 2]]) {
      if (Math.abs(A[p][q]) < 1e-300) continue;
      const th = (A[q][q] - A[p][p]) / (2 * A[p][q]);
      const t = Math.sign(th || 1) / (Math.abs(th) + Math.sqrt(th * th + 1));
      const c = 1 / Math.sqrt(t * t + 1), s = t * c;
      for (let k = 0; k < 3; k++) { const akp = A[k][p], akq = A[k][q]; A[k][p] = c * akp - s * akq; A[k][q] = s * akp + c * akq; }
      for (let k = 0; k < 3; k++) { const apk = A[p][k], aqk = A[q][k]; A[p][k] = c * apk - s * aqk; A[q][k] = s * apk + c * aqk; }
      for (let k = 0; k < 3; k++) { const vkp = V[k][p], vkq = V[k][q]; V[k][p] = c * vkp - s * vkq; V[k][q] = s * vkp + c * vkq; }
    }
  }
  return [[A[0][0], A[1][1], A[2][2]], V];
}

async function showPick(hit) {
  const info = S.nodes.get(hit.node), n = info.n, buf = await pickData(hit.node);
  const f64 = new Float64Array(buf, 0, 5 * n), f32 = new Float32Array(buf, 40 * n, 7 * n);
  const g = (k) => f64[5 * hit.i + k], h = (k) => f32[7 * hit.i + k];
  const p = { node: hit.node, index: hit.i, x: g(0), y: g(1), z: g(2), gps_time: g(3), shot_id: g(4),
    sigma_x: h(0), sigma_y: h(1), sigma_z: h(2), cov_xy: h(3), cov_xz: h(4), cov_yz: h(5), sigma_3d: h(6) };
  const C = [[p.sigma_x ** 2, p.cov_xy, p.cov_xz], [p.cov_xy, p.sigma_y ** 2, p.cov_yz], [p.cov_xz, p.cov_yz, p.sigma_z ** 2]];
  const [ev, V] = eigSym3(C);
  p.axes_m = ev.map((v) => Math.sqrt(Math.max(v, 0)));
  const gps = p.gps_time + (S.meta.gps_time_offset_s || 0), week = Math.floor(gps / 604800);
  p.gps_s = gps;
  S.lastPick = p;
  const el = $('mm-pick');
  el.hidden = false;
  el.dataset.shotId = String(p.shot_id);
  el.dataset.pick = JSON.stringify(p);
  const mm = (v) => (v * 1000).toFixed(2);
  const rows = [
    ['x', p.x.toFixed(4) + ' m'], ['y', p.y.toFixed(4) + ' m'], ['z', p.z.toFixed(4) + ' m'],
    ['GPS time', `${gps.toFixed(6)} s (week ${week}, ${(gps - week * 604800).toFixed(3)} s)`],
    ['gps_time in the LAZ', p.gps_time.toFixed(6)], ['shot id', String(p.shot_id)],
    ['sigma x / y / z', `${mm(p.sigma_x)} / ${mm(p.sigma_y)} / ${mm(p.sigma_z)} mm`],
    ['cov xy / xz / yz', `${(p.cov_xy * 1e6).toFixed(3)} / ${(p.cov_xz * 1e6).toFixed(3)} / ${(p.cov_yz * 1e6).toFixed(3)} mm²`],
    ['sigma_3d', mm(p.sigma_3d) + ' mm'],
    ['ellipsoid semi-axes (1 sigma)', p.axes_m.map(mm).join(' / ') + ' mm'],
  ];
  const tv = info ? S.meta.attributes.find((a) => a.name === 'true_error') : null;
  if (tv) {
    const nd = S.loaded.get(hit.node);
    if (nd) rows.push(['true error (3D)', mm(nd.values.true_error[hit.i]) + ' mm']);
  }
  $('mm-pick-table').innerHTML = rows.map(([k, v]) => `<tr><th>${k}</th><td>${v}</td></tr>`).join('');
  drawEllipsoid(p, V);
}

function drawEllipsoid(p, V) {
  if (S.pickMarker) { scene.remove(S.pickMarker); S.pickMarker.traverse((o) => o.geometry && o.geometry.dispose()); }
  const k = Number($('mm-exag').value), o = S.meta.offset;
  const grp = new THREE.Group();
  const mesh = new THREE.Mesh(new THREE.SphereGeometry(1, 24, 16),
    new THREE.MeshBasicMaterial({ color: 0xff3366, wireframe: true, transparent: true, opacity: 0.8 }));
  const basis = new THREE.Matrix4().makeBasis(
    new THREE.Vector3(V[0][0], V[1][0], V[2][0]), new THREE.Vector3(V[0][1], V[1][1], V[2][1]),
    new THREE.Vector3(V[0][2], V[1][2], V[2][2]));
  mesh.applyMatrix4(new THREE.Matrix4().makeScale(...p.axes_m.map((a) => Math.max(a * k, 1e-4))));
  mesh.applyMatrix4(basis);
  grp.add(mesh);
  grp.position.set(p.x - o[0], p.y - o[1], p.z - o[2]);
  S.pickMarker = grp;
  scene.add(grp);
  S.dirty = true;
}

async function pickAt(cx, cy) {
  const hit = nearestDrawn(cx, cy);
  if (!hit) { $('mm-pick').hidden = true; return null; }
  await showPick(hit);
  return S.lastPick;
}

let down = null;
renderer.domElement.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY]; });
renderer.domElement.addEventListener('pointerup', (e) => {
  if (down && Math.hypot(e.clientX - down[0], e.clientY - down[1]) < 4 && e.button === 0) pickAt(e.clientX, e.clientY);
  down = null;
});

// --- start --------------------------------------------------------------------------------------
async function start() {
  const r = await fetch('data/cloud.json');
  if (!r.ok) throw new Error(`data/cloud.json: HTTP ${r.status}`);
  const m = await r.json();
  S.meta = m;
  for (const info of m.nodes) {
    S.nodes.set(info.name, info);
    const [d, x, y, z] = info.name.split('-').map(Number);
    const parent = d === 0 ? '' : `${d - 1}-${x >> 1}-${y >> 1}-${z >> 1}`;
    if (!S.children.has(parent)) S.children.set(parent, []);
    S.children.get(parent).push(info);
  }
  const sel = $('mm-colour');
  for (const a of m.attributes) { const o = document.createElement('option'); o.value = a.name; o.textContent = a.label; sel.appendChild(o); }
  S.mode = m.attributes[0].name;
  sel.addEventListener('change', () => setMode(sel.value));
  $('mm-size').addEventListener('input', (e) => { material.size = Number(e.target.value); S.dirty = true; });
  $('mm-budget').addEventListener('change', (e) => { S.budget = Number(e.target.value); S.dirty = true; });
  $('mm-traj').addEventListener('change', (e) => { if (trajLine) trajLine.visible = e.target.checked; S.dirty = true; });
  $('mm-exag').addEventListener('change', () => { if (S.lastPick) showPick({ node: S.lastPick.node, i: S.lastPick.index }); });
  drawLegend();
  drawTrajectory();
  // start south of the data's box, looking down at it at 45 degrees, the whole box in view
  const lo = new THREE.Vector3(...m.bbox_lo), hi = new THREE.Vector3(...m.bbox_hi);
  const c = lo.clone().add(hi).multiplyScalar(0.5), rad = Math.max(0.5 * lo.distanceTo(hi), 1);
  const dist = 1.15 * rad / Math.tan(THREE.MathUtils.degToRad(camera.fov) / 2);
  controls.target.copy(c);
  camera.position.set(c.x, c.y - dist * Math.SQRT1_2, c.z + dist * Math.SQRT1_2);
  camera.far = 50 * (rad + dist); camera.near = Math.max(0.01, dist / 1e4);
  camera.updateProjectionMatrix();
  controls.update();
  resize();
  document.title = m.title || document.title;
  if (m.warnings && m.warnings.length) console.warn('viewer data: ' + m.warnings.join('; '));
}

function drawFrame() {
  camera.updateMatrixWorld();
  vp.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
  updateLod();
  const t0 = performance.now();
  renderer.render(scene, camera);
  return performance.now() - t0;
}

let lastFrame = 0;
function frame(now) {
  if (S.meta && S.dirty) {
    S.dirty = false;
    drawFrame();
    if (S.moving && lastFrame) {  // adapt the moving budget to the frame interval
      const dt = now - lastFrame;
      if (dt > 40) S.movingBudget = Math.max(50000, S.movingBudget * 0.7);
      else if (dt < 20) S.movingBudget = Math.min(S.budget, S.movingBudget * 1.15);
    }
  }
  lastFrame = now;
  requestAnimationFrame(frame);
}

start().then(() => requestAnimationFrame(frame)).catch((e) => { S.error = String(e); status(`error: ${e}`); });

window.mmViewer = {
  get ready() { return S.ready; },
  get error() { return S.error; },
  get meta() { return S.meta; },
  get lastPick() { return S.lastPick; },
  get visibleCount() { return S.visibleCount; },
  setMode, pickAt, colourOf: (name, v) => colourOf(attr(name), v),
  // client pixel of a point given in the file's coordinates (x, y, z)
  screenOf(x, y, z) {
    camera.updateMatrixWorld(); vp.multiplyMatrices(camera.projectionMatrix, camera.matrixWorldInverse);
    const o = S.meta.offset; return screenOfLocal(x - o[0], y - o[1], z - o[2]);
  },
  // up to k drawn points (node, index, position in file coordinates) to click on in tests
  drawnSample(k = 10) {
    const out = [], o = S.meta.offset;
    for (const nd of S.loaded.values()) {
      if (!nd.obj.visible) continue;
      const step = Math.max(1, Math.floor(nd.n / k));
      for (let i = 0; i < nd.n && out.length < k; i += step) {
        out.push({ node: nd.info.name, index: i, x: nd.pos[3 * i] + o[0], y: nd.pos[3 * i + 1] + o[1], z: nd.pos[3 * i + 2] + o[2] });
      }
      if (out.length >= k) break;
    }
    return out;
  },
  // the colour (0-1 RGB) a drawn point has, as the buffers hold it
  colourAt(node, i) { const nd = S.loaded.get(node); return nd ? Array.from(nd.colour.slice(3 * i, 3 * i + 3)) : null; },
  valueAt(node, i, name) { const nd = S.loaded.get(node); return nd ? (name === 'elevation' ? nd.pos[3 * i + 2] + S.meta.offset[2] : nd.values[name][i]) : null; },
  // mean wall time of n frames drawn while the camera orbits (benchmarks/viewer_bench.py), ms
  // (moving: with the moving budget, as while the user drags; its nodes must be loaded)
  benchFrames(n = 20, moving = false) {
    const gl = renderer.getContext(), px = new Uint8Array(4), was = S.moving;
    S.moving = moving;
    drawFrame(); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);
    const t0 = performance.now();
    for (let i = 0; i < n; i++) {
      controls._rotateLeft(0.02); controls.update();
      drawFrame(); gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px);  // waits for the frame
    }
    S.moving = was; S.dirty = true;
    return { ms: (performance.now() - t0) / n, points: S.visibleCount, budget: S.movingBudget };
  },
  setMovingBudget(n) { S.movingBudget = n; },
  lookAt(x, y, z, dist) {  // put the camera straight above a point (tests)
    const o = S.meta.offset; controls.target.set(x - o[0], y - o[1], z - o[2]);
    camera.position.set(x - o[0], y - o[1] - 0.01 * dist, z - o[2] + dist); controls.update(); S.dirty = true;
  },
};
