// bodyschema's viewer: draws the scene in #scene (bodyschema-view/1, SI units) with three.js.
// The robots' forward kinematics is done here, by three.js's scene graph, from their joints.
(function () {
  'use strict';
  const T = THREE;
  const errors = [];
  window.addEventListener('error', (e) => errors.push(String(e.message || e)));
  window.addEventListener('unhandledrejection', (e) => errors.push(String(e.reason)));

  const data = JSON.parse(document.getElementById('scene').textContent);
  const params = new URLSearchParams(location.search);
  const BG = 0x1d2129;
  const ROBOT = 0xb8c4d6;
  const GHOST = 0x7fa8ff;

  const canvas = document.getElementById('view');
  // A software rasteriser (SwiftShader, llvmpipe) draws about twice as fast without MSAA;
  // ?aa=1 or ?aa=0 decides instead.
  const software = (() => {
    try {
      const gl = document.createElement('canvas').getContext('webgl2');
      const info = gl && gl.getExtension('WEBGL_debug_renderer_info');
      const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : '';
      return /swiftshader|llvmpipe|softpipe|software/i.test(name);
    } catch (e) { return false; }
  })();
  const antialias = params.has('aa') ? params.get('aa') !== '0' : !software;
  const renderer = new T.WebGLRenderer({ canvas, antialias, preserveDrawingBuffer: true });
  renderer.setPixelRatio(window.devicePixelRatio || 1);
  const scene = new T.Scene();
  scene.background = new T.Color(BG);
  const cam = data.camera;
  const camera = new T.PerspectiveCamera(cam.fov_deg, 1, 0.005, 200);
  camera.up.set(cam.up[0], cam.up[1], cam.up[2]);
  camera.position.set(cam.eye[0], cam.eye[1], cam.eye[2]);
  const controls = new T.OrbitControls(camera, canvas);
  controls.target.set(cam.target[0], cam.target[1], cam.target[2]);
  controls.update();
  scene.add(new T.HemisphereLight(0xffffff, 0x8a94a8, 1.5));
  scene.add(new T.AmbientLight(0xffffff, 0.35));
  const sun = new T.DirectionalLight(0xffffff, 1.6);
  sun.position.set(cam.eye[0] - cam.target[0], cam.eye[1] - cam.target[1], cam.eye[2] - cam.target[2] + 1);
  scene.add(sun);

  const sceneSize = Math.hypot(cam.eye[0] - cam.target[0], cam.eye[1] - cam.target[1], cam.eye[2] - cam.target[2]);
  const marker = Math.max(0.004, 0.008 * sceneSize);
  const groups = {};
  function group(name) {
    if (!groups[name]) { groups[name] = new T.Group(); scene.add(groups[name]); }
    return groups[name];
  }
  const v3 = (a) => new T.Vector3(a[0], a[1], a[2]);
  function setPose(obj, p) {
    obj.position.set(p[0], p[1], p[2]);
    obj.quaternion.set(p[3], p[4], p[5], p[6]);
  }
  const Y = new T.Vector3(0, 1, 0);
  // A capsule from a to b (in the parent's frame).
  function capsule(parent, a, b, radius, material) {
    const d = new T.Vector3().subVectors(b, a);
    const length = d.length();
    if (length < 1e-4) return null;
    const mesh = new T.Mesh(new T.CapsuleGeometry(radius, length, 6, 14), material);
    mesh.position.copy(a).addScaledVector(d, 0.5);
    mesh.quaternion.setFromUnitVectors(Y, d.normalize());
    mesh.userData.length = length;
    parent.add(mesh);
    return mesh;
  }

  // Robots: one copy per layer that moves it; `executed` is solid, the others translucent.
  const layers = new Set();
  data.motions.forEach((m) => layers.add(m.layer));
  const instances = [];
  function buildRobot(ri, layer) {
    const r = data.robots[ri];
    const ghost = layer !== 'executed';
    const material = new T.MeshStandardMaterial({
      color: ghost ? GHOST : ROBOT, roughness: 0.55, metalness: 0.1,
      transparent: ghost, opacity: ghost ? 0.35 : 1, depthWrite: !ghost,
    });
    const root = new T.Group();
    setPose(root, r.base);
    group(ghost ? 'layer:' + layer : 'robots').add(root);
    const moving = [];
    const links = [];
    const frames = [];
    const origin = new T.Vector3();
    r.joints.forEach((j) => {
      const parent = j.parent === null ? root : moving[j.parent];
      const rest = new T.Group();
      setPose(rest, j.origin);
      parent.add(rest);
      links.push(capsule(parent, origin, rest.position.clone(), r.link_radius, material));
      const joint = new T.Mesh(new T.SphereGeometry(r.link_radius * 1.2, 16, 12), material);
      rest.add(joint);
      const m = new T.Group();
      rest.add(m);
      const axes = new T.AxesHelper(r.link_radius * 2.5);
      axes.material.depthTest = false;
      axes.renderOrder = 2;
      m.add(axes);
      frames.push(axes);
      moving.push(m);
    });
    r.frames.forEach((f) => {
      const parent = f.parent === null ? root : moving[f.parent];
      links.push(capsule(parent, origin, v3(f.offset), r.link_radius * 0.8, material));
    });
    const motions = data.motions.filter((m) => m.robot === ri && m.layer === layer)
      .sort((a, b) => a.t[0] - b.t[0]);
    const inst = { ri, layer, root, moving, links, frames, motions, posture: r.joints.map((j) => j.home) };
    instances.push(inst);
    return inst;
  }
  data.robots.forEach((r, ri) => {
    const mine = [...new Set(data.motions.filter((m) => m.robot === ri).map((m) => m.layer))];
    if (!mine.includes('executed')) mine.unshift('executed');
    mine.forEach((layer) => buildRobot(ri, layer));
  });

  // Index of the last sample at or before t (binary search) and the fraction to the next.
  function locate(ts, t) {
    if (t <= ts[0]) return [0, 0];
    const n = ts.length;
    if (t >= ts[n - 1]) return [n - 1, 0];
    let lo = 0, hi = n - 1;
    while (hi - lo > 1) { const mid = (lo + hi) >> 1; if (ts[mid] <= t) lo = mid; else hi = mid; }
    const span = ts[hi] - ts[lo];
    return [lo, span > 0 ? (t - ts[lo]) / span : 0];
  }
  const axis = new T.Vector3();
  function pose(inst, t) {
    const r = data.robots[inst.ri];
    const q = inst.posture;
    r.joints.forEach((j, i) => { q[i] = j.home; });
    inst.motions.forEach((m, k) => {
      if (k > 0 && t < m.t[0]) return;
      const [i, f] = locate(m.t, t);
      const n = m.joints.length;
      const i1 = Math.min(i + 1, m.t.length - 1);
      m.joints.forEach((j, c) => { q[j] = m.q[i * n + c] + f * (m.q[i1 * n + c] - m.q[i * n + c]); });
    });
    place(inst);
  }
  function place(inst) {
    const r = data.robots[inst.ri];
    r.joints.forEach((j, i) => {
      const node = inst.moving[i];
      axis.set(j.axis[0], j.axis[1], j.axis[2]);
      if (j.kind === 'prismatic') { node.position.copy(axis).multiplyScalar(inst.posture[i]); }
      else { node.quaternion.setFromAxisAngle(axis, inst.posture[i]); }
    });
  }

  // Live: the service's trajectory samples and joint states over a WebSocket move the robot.
  const live = data.live ? {
    connected: false, received: 0, trajectory: 0, jointStates: 0, latenciesMs: [], arrivalsMs: [], last: null,
    pending: [], instance: instances.find((i) => i.ri === data.live.robot && i.layer === 'executed'),
  } : null;
  if (live) {
    const index = new Map(data.robots[data.live.robot].joints.map((j, i) => [j.name, i]));
    const set = (names, values) => names.forEach((n, k) => {
      const i = index.get(n);
      if (i !== undefined && Number.isFinite(values[k])) live.instance.posture[i] = values[k];
    });
    set(data.live.joints, data.live.initial);
    const url = (location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + data.live.path;
    const connect = () => {
      const ws = new WebSocket(url);
      ws.onopen = () => { live.connected = true; };
      ws.onclose = () => { live.connected = false; setTimeout(connect, 1000); };
      ws.onmessage = (e) => {
        const m = JSON.parse(e.data);
        const d = m.data;
        set(d.name || data.live.joints, d.position_rad);
        live.received += 1;
        dirty = true;
        if (m.topic === 'trajectory') {
          live.trajectory += 1;
          live.pending.push({ motion: d.motion, seq: d.seq, stamp_s: d.stamp_s, last: d.last });
          live.arrivalsMs.push(performance.timeOrigin + performance.now() - 1000 * d.stamp_s);
        } else {
          live.jointStates += 1;
        }
      };
    };
    connect();
  }

  // Paths: the whole path faint, the part travelled so far bright, and a ball at the point now.
  const paths = data.paths.map((p) => {
    const colour = new T.Color(p.colour);
    const geometry = new T.BufferGeometry();
    geometry.setAttribute('position', new T.Float32BufferAttribute(p.points, 3));
    const make = (opacity) => {
      const material = p.dashed
        ? new T.LineDashedMaterial({ color: colour, dashSize: marker * 1.5, gapSize: marker, transparent: true, opacity })
        : new T.LineBasicMaterial({ color: colour, transparent: true, opacity });
      const line = new T.Line(geometry, material);
      line.computeLineDistances();
      group('paths').add(line);
      return line;
    };
    make(0.3);
    const done = make(1);
    const head = new T.Mesh(new T.SphereGeometry(marker * 0.8, 14, 10), new T.MeshBasicMaterial({ color: colour }));
    group('paths').add(head);
    return { p, done, head };
  });
  function movePaths(t) {
    paths.forEach(({ p, done, head }) => {
      const [i, f] = locate(p.t, t);
      const i1 = Math.min(i + 1, p.t.length - 1);
      done.geometry.setDrawRange(0, i + 1);
      const a = p.points;
      head.position.set(
        a[3 * i] + f * (a[3 * i1] - a[3 * i]),
        a[3 * i + 1] + f * (a[3 * i1 + 1] - a[3 * i + 1]),
        a[3 * i + 2] + f * (a[3 * i1 + 2] - a[3 * i + 2]));
    });
  }

  data.goals.forEach((g) => {
    const m = new T.Mesh(new T.SphereGeometry(marker, 16, 12), new T.MeshBasicMaterial({ color: 0xff4d6d }));
    m.position.copy(v3(g.position));
    group('goals').add(m);
    if (g.axis) {
      const tip = v3(g.position).addScaledVector(v3(g.axis), marker * 8);
      const geometry = new T.BufferGeometry().setFromPoints([v3(g.position), tip]);
      group('goals').add(new T.Line(geometry, new T.LineBasicMaterial({ color: 0xff4d6d })));
    }
  });
  data.volumes.forEach((v) => {
    const size = [v.max[0] - v.min[0], v.max[1] - v.min[1], v.max[2] - v.min[2]];
    const box = new T.BoxGeometry(size[0], size[1], size[2]);
    const centre = new T.Vector3((v.min[0] + v.max[0]) / 2, (v.min[1] + v.max[1]) / 2, (v.min[2] + v.max[2]) / 2);
    const edges = new T.LineSegments(new T.EdgesGeometry(box), new T.LineBasicMaterial({ color: 0x59c3c3 }));
    edges.position.copy(centre);
    const fill = new T.Mesh(box, new T.MeshBasicMaterial({ color: 0x59c3c3, transparent: true, opacity: 0.06, depthWrite: false }));
    fill.position.copy(centre);
    group('volumes').add(edges, fill);
  });
  data.solids.forEach((s) => {
    const material = new T.MeshStandardMaterial({ color: new T.Color(s.colour), roughness: 0.8, transparent: true, opacity: 0.9 });
    const d = s.solid;
    let mesh;
    if (d.kind === 'box') {
      mesh = new T.Mesh(new T.BoxGeometry(d.size[0], d.size[1], d.size[2]), material);
      mesh.position.copy(v3(d.center));
    } else if (d.kind === 'sphere') {
      mesh = new T.Mesh(new T.SphereGeometry(d.radius, 24, 16), material);
      mesh.position.copy(v3(d.center));
    } else {
      mesh = new T.Mesh(new T.CylinderGeometry(d.radius, d.radius, d.height, 28), material);
      mesh.quaternion.setFromUnitVectors(Y, new T.Vector3(0, 0, 1));
      mesh.position.set(d.base[0], d.base[1], d.base[2] + d.height / 2);
    }
    group('solids').add(mesh);
  });
  data.approaches.forEach((a) => {
    const material = new T.LineBasicMaterial({ color: 0xff3b30, depthTest: false });
    const line = new T.Line(new T.BufferGeometry().setFromPoints([v3(a.a), v3(a.b)]), material);
    line.renderOrder = 3;
    group('approaches').add(line);
    [a.a, a.b].forEach((p) => {
      const ball = new T.Mesh(new T.SphereGeometry(marker * 0.6, 12, 8), new T.MeshBasicMaterial({ color: 0xff3b30, depthTest: false }));
      ball.renderOrder = 3;
      ball.position.copy(v3(p));
      group('approaches').add(ball);
    });
  });

  // The floor grid, under everything drawn.
  const extent = new T.Box3().setFromObject(scene);
  const floor = Math.min(0, isFinite(extent.min.z) ? extent.min.z : 0);
  const span = Math.max(1, Math.ceil(2 * sceneSize));
  const grid = new T.GridHelper(span, span * 10, 0x4a5366, 0x2e3440);
  grid.quaternion.setFromUnitVectors(Y, new T.Vector3(0, 0, 1));
  grid.position.set(cam.target[0], cam.target[1], floor);
  group('grid').add(grid);

  // Time.
  let t0 = Infinity, t1 = -Infinity;
  data.motions.forEach((m) => { t0 = Math.min(t0, m.t[0]); t1 = Math.max(t1, m.t[m.t.length - 1]); });
  data.paths.forEach((p) => { t0 = Math.min(t0, p.t[0]); t1 = Math.max(t1, p.t[p.t.length - 1]); });
  if (!isFinite(t0)) { t0 = 0; t1 = 0; }
  let now = params.has('t') ? Math.min(t1, Math.max(t0, Number(params.get('t')) || 0)) : t0;
  let playing = !params.has('t') && !params.has('paused') && t1 > t0;
  let speed = 1;
  // Frames are drawn when something changed (time, camera, a switch, a live message, the
  // window), so an idle page costs nothing and a live sample never waits behind a redundant frame.
  let dirty = true;
  const redraw = () => { dirty = true; };
  controls.addEventListener('change', redraw);

  // The legend and the controls.
  const el = (tag, attrs, text) => {
    const e = document.createElement(tag);
    Object.entries(attrs || {}).forEach(([k, v]) => e.setAttribute(k, v));
    if (text !== undefined) e.textContent = text;
    return e;
  };
  const legend = el('div', { id: 'legend' });
  legend.appendChild(el('h1', {}, data.title));
  data.notes.forEach((n) => legend.appendChild(el('p', {}, n)));
  const show = el('details', { open: '' });
  show.appendChild(el('summary', {}, 'show'));
  function toggle(id, label, objects, on) {
    const box = el('input', { type: 'checkbox', id });
    box.checked = on;
    const apply = () => { objects().forEach((o) => { o.visible = box.checked; }); dirty = true; };
    box.addEventListener('change', apply);
    apply();
    const l = el('label');
    l.appendChild(box);
    l.appendChild(document.createTextNode(' ' + label));
    show.appendChild(l);
  }
  toggle('show-frames', 'joint frames', () => instances.flatMap((i) => i.frames), true);
  toggle('show-grid', 'floor grid', () => [group('grid')], true);
  if (data.paths.length) toggle('show-paths', 'paths', () => [group('paths')], true);
  if (data.goals.length) toggle('show-goals', 'goals', () => [group('goals')], true);
  if (data.volumes.length) toggle('show-volumes', 'volumes', () => [group('volumes')], true);
  if (data.solids.length) toggle('show-solids', 'objects', () => [group('solids')], true);
  if (data.approaches.length) toggle('show-approaches', 'closest approach', () => [group('approaches')], true);
  [...layers].filter((l) => l !== 'executed').forEach((l, k) =>
    toggle('show-layer-' + k, l + ' (translucent)', () => [group('layer:' + l)], true));
  legend.appendChild(show);
  const entries = data.robots.length + data.paths.length + data.goals.length + data.volumes.length
    + data.solids.length + data.approaches.length;
  const items = el('details', entries <= 10 ? { open: '' } : {});
  items.appendChild(el('summary', {}, 'legend'));
  const item = (colour, text) => {
    const row = el('div', { class: 'item' });
    const sw = el('span', { class: 'swatch' });
    sw.style.background = colour;
    row.appendChild(sw);
    row.appendChild(el('span', {}, text));
    items.appendChild(row);
  };
  data.robots.forEach((r) => item('#b8c4d6', 'robot: ' + r.name + ' (' + r.joints.length + ' joints)'));
  [...layers].filter((l) => l !== 'executed').forEach((l) => item('#7fa8ff', l));
  data.paths.forEach((p) => item(p.colour, p.label + (p.dashed ? ' (dashed)' : '')));
  data.goals.forEach((g) => item('#ff4d6d', g.label));
  data.volumes.forEach((v) => item('#59c3c3', v.label));
  data.solids.forEach((s) => item(s.colour, s.label));
  data.approaches.forEach((a) => item('#ff3b30', a.label + ': ' + (a.distance * 1e3).toFixed(1) + ' mm at ' + a.t.toFixed(2) + ' s'));
  legend.appendChild(items);
  document.body.appendChild(legend);

  const bar = el('div', { id: 'bar' });
  const play = el('button', { id: 'play', type: 'button' });
  const slider = el('input', { id: 'time', type: 'range', min: '0', max: '1000', step: '1', value: '0' });
  const speeds = el('select', { id: 'speed', title: 'speed' });
  [0.1, 0.25, 0.5, 1, 2, 4].forEach((s) => {
    const o = el('option', { value: String(s) }, s + 'x');
    if (s === 1) o.selected = true;
    speeds.appendChild(o);
  });
  const clock = el('span', { id: 'clock' });
  bar.append(play, slider, speeds, clock);
  document.body.appendChild(bar);
  const label = () => { play.textContent = playing ? 'pause' : 'play'; };
  play.addEventListener('click', () => {
    if (!playing && now >= t1) now = t0;
    playing = !playing && t1 > t0;
    label();
    dirty = true;
  });
  slider.addEventListener('input', () => { now = t0 + (t1 - t0) * Number(slider.value) / 1000; playing = false; label(); dirty = true; });
  speeds.addEventListener('change', () => { speed = Number(speeds.value); });
  label();

  function update() {
    instances.forEach((inst) => { if (!live || inst !== live.instance) pose(inst, now); });
    if (live) place(live.instance);
    movePaths(now);
    if (document.activeElement !== slider) slider.value = String(t1 > t0 ? Math.round(1000 * (now - t0) / (t1 - t0)) : 0);
    clock.textContent = live
      ? (live.connected ? 'live, ' + live.received + ' received' : 'live: connecting')
      : now.toFixed(2) + ' / ' + t1.toFixed(2) + ' s';
  }
  function resize() {
    const w = window.innerWidth, h = window.innerHeight;
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    dirty = true;
  }
  window.addEventListener('resize', resize);
  resize();

  let frames = 0;
  let last = null;
  const api = {
    errors,
    antialias,
    frames: () => frames,
    loadMs: null,
    time: () => now,
    range: () => [t0, t1],
    live: () => live && {
      connected: live.connected, received: live.received, trajectory: live.trajectory,
      jointStates: live.jointStates, last: live.last, latenciesMs: live.latenciesMs,
      arrivalsMs: live.arrivalsMs,
    },
    playing: () => playing,
    setTime: (t) => { now = Math.min(t1, Math.max(t0, t)); playing = false; label(); update(); renderer.render(scene, camera); },
    // The world segments each copy's links are drawn along, as three.js placed them.
    linkSegments: (ri, layer) => {
      const inst = instances.find((i) => i.ri === ri && i.layer === (layer || 'executed'));
      scene.updateMatrixWorld(true);
      return inst.links.filter((l) => l).map((l) => {
        const half = l.userData.length / 2;
        return [l.localToWorld(new T.Vector3(0, -half, 0)).toArray(), l.localToWorld(new T.Vector3(0, half, 0)).toArray()];
      });
    },
    // Where a world point lands on the canvas (CSS pixels from the top left).
    project: (p) => {
      const v = v3(p).project(camera);
      const r = canvas.getBoundingClientRect();
      return [r.left + (v.x + 1) / 2 * r.width, r.top + (1 - v.y) / 2 * r.height];
    },
  };
  window.bodyschemaView = api;
  function frame(ms) {
    if (playing && last !== null) {
      now += speed * (ms - last) / 1000;
      if (now >= t1) { now = t1; playing = false; label(); }
    }
    last = ms;
    controls.update();
    if (!dirty && !playing) { requestAnimationFrame(frame); return; }
    dirty = false;
    update();
    renderer.render(scene, camera);
    if (live && live.pending.length) {
      // The samples this frame drew: from the time each was published for to now.
      const wall = (performance.timeOrigin + performance.now()) / 1000;
      live.pending.forEach((p) => { live.latenciesMs.push(1000 * (wall - p.stamp_s)); live.last = p; });
      live.pending = [];
    }
    frames += 1;
    if (api.loadMs === null) api.loadMs = performance.now();
    requestAnimationFrame(frame);
  }
  requestAnimationFrame(frame);
})();
