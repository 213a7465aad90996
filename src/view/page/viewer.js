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

  // Visual elements (URDF <visual>): each embedded mesh parsed once, from its bytes (no
  // network), then cloned per visual and per copy of the robot.
  const Z = new T.Vector3(0, 0, 1);
  const meshErrors = [];
  const templates = [];
  // A COLLADA file's textures are not embedded: every image it asks for is a blank pixel.
  new T.ColladaLoader().manager.setURLModifier(() =>
    'data:image/png;base64,iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAQAAAC1HAwCAAAAC0lEQVR42mP8/x8AAwMCAO+ip1sAAAAASUVORK5CYII=');
  function bytesOf(b64) {
    const s = atob(b64);
    const out = new Uint8Array(s.length);
    for (let i = 0; i < s.length; i++) out[i] = s.charCodeAt(i);
    return out;
  }
  function parseMesh(m) {
    const bytes = bytesOf(m.base64);
    if (m.format === 'stl') {
      const g = new T.STLLoader().parse(bytes.buffer);
      if (!g.attributes.position || g.attributes.position.count === 0) throw new Error('no triangles');
      // Many exporters write zero facet normals: the triangles' own are used.
      g.deleteAttribute('normal');
      g.computeVertexNormals();
      return new T.Mesh(g);
    }
    const text = new TextDecoder().decode(bytes);
    let object;
    if (m.format === 'obj') object = new T.OBJLoader().parse(text);
    else {
      const dae = new T.ColladaLoader().parse(text, '');
      if (!dae || !dae.scene) throw new Error('no scene');
      // As ROS reads COLLADA: its unit, but not its up axis (the link frame is the mesh's frame).
      dae.scene.rotation.set(0, 0, 0);
      object = dae.scene;
    }
    object.traverse((o) => { if (o.isMesh && !o.geometry.attributes.normal) o.geometry.computeVertexNormals(); });
    return object;
  }
  function template(i) {
    if (templates[i] === undefined) {
      try { templates[i] = { object: parseMesh(data.meshes[i]) }; }
      catch (e) {
        templates[i] = { error: String((e && e.message) || e) };
        meshErrors.push(data.meshes[i].file + ': ' + templates[i].error);
      }
    }
    return templates[i];
  }
  const materials = new Map();
  function visualMaterial(rgba, ghost) {
    const key = ghost ? 'ghost' : JSON.stringify(rgba);
    if (!materials.has(key)) {
      const color = new T.Color(ghost ? GHOST : ROBOT);
      if (rgba && !ghost) color.setRGB(rgba[0], rgba[1], rgba[2], T.SRGBColorSpace);
      const opacity = ghost ? 0.35 : (rgba ? rgba[3] : 1);
      materials.set(key, new T.MeshStandardMaterial({
        color, roughness: 0.55, metalness: 0.1, side: T.DoubleSide,
        transparent: opacity < 1, opacity, depthWrite: opacity >= 1,
      }));
    }
    return materials.get(key);
  }
  // A COLLADA mesh keeps its own (named) materials unless the URDF gives a colour; the loader's
  // stand-ins for none are unnamed or '__DEFAULT'. A translucent copy gets clones, tinted and
  // see-through.
  function dress(object, v, ghost, own) {
    object.traverse((o) => {
      if (!o.isMesh) return;
      const f = (m) => {
        if (!own || v.rgba || !m || !m.name || m.name === '__DEFAULT') return visualMaterial(v.rgba, ghost);
        if (!ghost) return m;
        const c = m.clone();
        c.transparent = true;
        c.opacity = 0.35 * c.opacity;
        c.depthWrite = false;
        if (c.color) c.color.set(GHOST);
        return c;
      };
      o.material = Array.isArray(o.material) ? o.material.map(f) : f(o.material);
    });
  }
  function visualNode(v, ghost) {
    const g = v.geometry;
    let shape;
    if (g.kind === 'mesh') {
      const t = template(g.mesh);
      if (t.error) return null;
      shape = new T.Group();
      shape.scale.set(g.scale[0], g.scale[1], g.scale[2]);
      const copy = t.object.clone(true);
      dress(copy, v, ghost, data.meshes[g.mesh].format === 'dae');
      shape.add(copy);
    } else {
      const material = visualMaterial(v.rgba, ghost);
      if (g.kind === 'box') shape = new T.Mesh(new T.BoxGeometry(g.size[0], g.size[1], g.size[2]), material);
      else if (g.kind === 'sphere') shape = new T.Mesh(new T.SphereGeometry(g.radius, 24, 16), material);
      else {
        // URDF cylinders and capsules lie along z, three.js's along y.
        shape = new T.Mesh(g.kind === 'cylinder'
          ? new T.CylinderGeometry(g.radius, g.radius, g.length, 28)
          : new T.CapsuleGeometry(g.radius, g.length, 6, 14), material);
        shape.quaternion.setFromUnitVectors(Y, Z);
      }
    }
    const node = new T.Group();
    setPose(node, v.origin);
    node.add(shape);
    return node;
  }

  // Robots: one copy per layer that moves it; `executed` is solid, the others translucent.
  const layers = new Set();
  data.motions.forEach((m) => layers.add(m.layer));
  const instances = [];
  function buildRobot(ri, layer) {
    const r = data.robots[ri];
    const ghost = layer !== 'executed';
    // A robot given its own colour (and opacity) keeps it on its solid copy.
    const opacity = ghost ? 0.35 : (r.opacity || 1);
    const material = new T.MeshStandardMaterial({
      color: ghost ? GHOST : (r.colour || ROBOT), roughness: 0.55, metalness: 0.1,
      transparent: opacity < 1, opacity, depthWrite: opacity >= 1,
    });
    const root = new T.Group();
    setPose(root, r.base);
    group(ghost ? 'layer:' + layer : 'robots').add(root);
    const moving = [];
    const rests = [];
    const frames = [];
    r.joints.forEach((j) => {
      const parent = j.parent === null ? root : moving[j.parent];
      const rest = new T.Group();
      setPose(rest, j.origin);
      parent.add(rest);
      rests.push(rest);
      const m = new T.Group();
      rest.add(m);
      const axes = new T.AxesHelper(r.link_radius * 2.5);
      axes.material.depthTest = false;
      axes.renderOrder = 2;
      m.add(axes);
      frames.push(axes);
      moving.push(m);
    });
    // The joints (null: the base) whose links their visuals draw; a mesh that cannot be parsed
    // puts its joint's capsules back.
    const byVisuals = new Set(r.drawn_by_visuals || []);
    const visuals = [];
    (r.visuals || []).forEach((v) => {
      const node = visualNode(v, ghost);
      if (!node) { byVisuals.delete(v.parent); return; }
      (v.parent === null ? root : moving[v.parent]).add(node);
      visuals.push({ v, node });
    });
    const links = [];
    const origin = new T.Vector3();
    r.joints.forEach((j, i) => {
      const parent = j.parent === null ? root : moving[j.parent];
      if (!byVisuals.has(j.parent)) links.push(capsule(parent, origin, rests[i].position.clone(), r.link_radius, material));
      if (!byVisuals.has(j.parent) || !byVisuals.has(i)) {
        rests[i].add(new T.Mesh(new T.SphereGeometry(r.link_radius * 1.2, 16, 12), material));
      }
    });
    r.frames.forEach((f) => {
      const parent = f.parent === null ? root : moving[f.parent];
      if (!byVisuals.has(f.parent)) links.push(capsule(parent, origin, v3(f.offset), r.link_radius * 0.8, material));
    });
    const motions = data.motions.filter((m) => m.robot === ri && m.layer === layer)
      .sort((a, b) => a.t[0] - b.t[0]);
    const inst = { ri, layer, root, moving, links, frames, visuals, motions, posture: r.joints.map((j) => j.home) };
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
  // Each is a thin tube (WebGL lines are one pixel wide), about three pixels across at the
  // starting zoom; a dashed path is a tube per dash. The other lines are tubes of that width.
  // Four sides: at a few pixels across a square tube looks round, at a third of the cost of more.
  const TUBE_SIDES = 4;
  const tubeRadius = 0.002 * sceneSize;
  const X = new T.Vector3(1, 0, 0);
  // One straight piece of tube from a to b: its corners into pos, its triangles into index.
  const tubeD = new T.Vector3(), tubeU = new T.Vector3(), tubeW = new T.Vector3();
  function tubePiece(pos, index, a, b) {
    const d = tubeD.subVectors(b, a).normalize(), u = tubeU, w = tubeW;
    u.crossVectors(d, Math.abs(d.z) < 0.9 ? Z : X).normalize();
    w.crossVectors(d, u);
    const base = pos.length / 3;
    for (let k = 0; k < TUBE_SIDES; k++) {
      const ang = 2 * Math.PI * k / TUBE_SIDES;
      const c = Math.cos(ang) * tubeRadius, s = Math.sin(ang) * tubeRadius;
      const ox = u.x * c + w.x * s, oy = u.y * c + w.y * s, oz = u.z * c + w.z * s;
      pos.push(a.x + ox, a.y + oy, a.z + oz, b.x + ox, b.y + oy, b.z + oz);
    }
    for (let k = 0; k < TUBE_SIDES; k++) {
      const a0 = base + 2 * k, a1 = base + 2 * ((k + 1) % TUBE_SIDES);
      index.push(a0, a0 + 1, a1, a1, a0 + 1, a1 + 1);
    }
  }
  // Straight segments ([a, b] pairs) as one tube geometry: the lines other than paths (a
  // closest approach, a goal's axis, a volume's edges), as wide as the paths.
  function tubes(pairs) {
    const pos = [], index = [];
    pairs.forEach(([a, b]) => { if (a.distanceTo(b) > 1e-9) tubePiece(pos, index, a, b); });
    const g = new T.BufferGeometry();
    g.setAttribute('position', new T.Float32BufferAttribute(pos, 3));
    g.setIndex(index);
    return g;
  }
  function tube(points, dashed) {
    const n = points.length / 3;
    const pos = [], index = [];
    const upto = [0]; // indices drawn once sample i is reached: the segments before it
    const A = new T.Vector3(), B = new T.Vector3();
    const piece = (a, b) => tubePiece(pos, index, a, b);
    const dash = marker * 1.5, period = marker * 2.5;
    // Samples closer than STEP along a straight run share one piece: a 1,001-sample reach
    // becomes a few tens of pieces, and the bright part lags the ball by less than its radius.
    const step = 0.5 * marker;
    const keep = [0];
    const C = new T.Vector3(), D = new T.Vector3();
    for (let i = 1; i + 1 < n; i++) {
      A.fromArray(points, 3 * keep[keep.length - 1]);
      B.fromArray(points, 3 * i);
      C.fromArray(points, 3 * i + 3);
      const chord = A.distanceTo(B);
      if (chord >= step) { keep.push(i); continue; }
      D.subVectors(B, A);
      C.sub(B);
      if (chord > 1e-9 && C.lengthSq() > 0 && D.angleTo(C) > 0.35) keep.push(i);
    }
    if (n > 1) keep.push(n - 1);
    let along = 0;
    const P = new T.Vector3(), Q = new T.Vector3();
    for (let k = 0; k + 1 < keep.length; k++) {
      const i = keep[k], j = keep[k + 1];
      A.fromArray(points, 3 * i);
      B.fromArray(points, 3 * j);
      const before = index.length;
      const length = A.distanceTo(B);
      if (length > 1e-9) {
        if (!dashed) piece(A, B);
        else {
          // Dash m covers [m period, m period + dash), counted by m so rounding cannot stall.
          for (let m = Math.floor(along / period); m * period < along + length; m++) {
            const from = Math.max(along, m * period), to = Math.min(along + length, m * period + dash);
            if (to - from > 1e-9) {
              P.lerpVectors(A, B, (from - along) / length);
              Q.lerpVectors(A, B, (to - along) / length);
              piece(P, Q);
            }
          }
        }
      }
      along += length;
      for (let s = i + 1; s < j; s++) upto.push(before);
      upto.push(index.length);
    }
    const position = new T.Float32BufferAttribute(pos, 3);
    // Two geometries on the same buffers: the part travelled and the rest, drawn apart.
    const whole = new T.BufferGeometry();
    whole.setAttribute('position', position);
    whole.setIndex(index);
    const part = new T.BufferGeometry();
    part.setAttribute('position', position);
    part.setIndex(whole.index);
    return { whole, part, upto };
  }
  const paths = data.paths.map((p) => {
    const colour = new T.Color(p.colour);
    const t = tube(p.points, p.dashed);
    const rest = new T.Mesh(t.whole, new T.MeshBasicMaterial({ color: colour, transparent: true, opacity: 0.3, depthWrite: false }));
    group('paths').add(rest);
    const done = new T.Mesh(t.part, new T.MeshBasicMaterial({ color: colour }));
    group('paths').add(done);
    const head = new T.Mesh(new T.SphereGeometry(Math.max(marker * 0.8, 2 * tubeRadius), 14, 10), new T.MeshBasicMaterial({ color: colour }));
    group('paths').add(head);
    return { p, done, rest, head, upto: t.upto };
  });
  function movePaths(t) {
    paths.forEach(({ p, done, rest, head, upto }) => {
      const [i, f] = locate(p.t, t);
      const i1 = Math.min(i + 1, p.t.length - 1);
      // The bright part up to the sample now, the faint one after it: each triangle drawn once.
      done.geometry.setDrawRange(0, upto[i]);
      rest.geometry.setDrawRange(upto[i], upto[upto.length - 1] - upto[i]);
      const a = p.points;
      head.position.set(
        a[3 * i] + f * (a[3 * i1] - a[3 * i]),
        a[3 * i + 1] + f * (a[3 * i1 + 1] - a[3 * i + 1]),
        a[3 * i + 2] + f * (a[3 * i1 + 2] - a[3 * i + 2]));
    });
  }

  // Skeletons: balls at their points and links between them, over everything else so that a
  // body inside another's capsules still shows.
  const skeletons = (data.skeletons || []).map((s) => {
    const material = new T.MeshBasicMaterial({ color: new T.Color(s.colour), depthTest: false, transparent: true });
    const balls = [];
    for (let k = 0; k < s.n_points; k++) {
      const b = new T.Mesh(new T.SphereGeometry(2 * s.radius, 14, 10), material);
      b.renderOrder = 4;
      group('skeletons').add(b);
      balls.push(b);
    }
    // A unit cylinder along y, stretched to each link's length.
    const rod = new T.CylinderGeometry(s.radius, s.radius, 1, 10);
    const links = s.links.map(() => {
      const m = new T.Mesh(rod, material);
      m.renderOrder = 4;
      group('skeletons').add(m);
      return m;
    });
    return { s, balls, links };
  });
  const dir = new T.Vector3();
  function moveSkeletons(t) {
    skeletons.forEach((x) => {
      const s = x.s, per = 3 * s.n_points;
      const [i, f] = locate(s.t, t);
      const i1 = Math.min(i + 1, s.t.length - 1);
      const a = s.points;
      x.balls.forEach((b, k) => {
        const o = i * per + 3 * k, o1 = i1 * per + 3 * k;
        b.position.set(a[o] + f * (a[o1] - a[o]), a[o + 1] + f * (a[o1 + 1] - a[o + 1]), a[o + 2] + f * (a[o1 + 2] - a[o + 2]));
      });
      x.links.forEach((m, l) => {
        const [p, q] = s.links[l];
        const A = x.balls[p].position, B = x.balls[q].position;
        dir.subVectors(B, A);
        const length = dir.length();
        m.visible = length > 1e-6;
        if (!m.visible) return;
        m.position.copy(A).addScaledVector(dir, 0.5);
        m.quaternion.setFromUnitVectors(Y, dir.divideScalar(length));
        m.scale.set(1, length, 1);
      });
    });
  }

  data.goals.forEach((g) => {
    const m = new T.Mesh(new T.SphereGeometry(marker, 16, 12), new T.MeshBasicMaterial({ color: 0xff4d6d }));
    m.position.copy(v3(g.position));
    group('goals').add(m);
    if (g.axis) {
      const tip = v3(g.position).addScaledVector(v3(g.axis), marker * 8);
      group('goals').add(new T.Mesh(tubes([[v3(g.position), tip]]), new T.MeshBasicMaterial({ color: 0xff4d6d })));
    }
  });
  data.volumes.forEach((v) => {
    const size = [v.max[0] - v.min[0], v.max[1] - v.min[1], v.max[2] - v.min[2]];
    const box = new T.BoxGeometry(size[0], size[1], size[2]);
    const centre = new T.Vector3((v.min[0] + v.max[0]) / 2, (v.min[1] + v.max[1]) / 2, (v.min[2] + v.max[2]) / 2);
    // The twelve edges: between corners that differ along one axis.
    const corner = (i) => new T.Vector3(i & 1 ? v.max[0] : v.min[0], i & 2 ? v.max[1] : v.min[1], i & 4 ? v.max[2] : v.min[2]);
    const pairs = [];
    for (let i = 0; i < 8; i++) [1, 2, 4].forEach((bit) => { if (!(i & bit)) pairs.push([corner(i), corner(i | bit)]); });
    const edges = new T.Mesh(tubes(pairs), new T.MeshBasicMaterial({ color: 0x59c3c3 }));
    const fill = new T.Mesh(box, new T.MeshBasicMaterial({ color: 0x59c3c3, transparent: true, opacity: 0.06, depthWrite: false }));
    fill.position.copy(centre);
    group('volumes').add(edges, fill);
  });
  const tracked = [];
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
    // The mesh's own orientation (a cylinder's y turned to z), under the track's turn.
    if (s.track) tracked.push({ s, mesh, at: mesh.position.clone(), rest: mesh.quaternion.clone() });
  });
  // Solids that move (a carried fuse, a pushed box): centre at their offset now, turned about
  // it by their rotation where the track has one.
  const qa = new T.Quaternion(), qb = new T.Quaternion();
  function moveSolids(t) {
    tracked.forEach(({ s, mesh, at, rest }) => {
      const tr = s.track;
      const [i, f] = locate(tr.t, t);
      const i1 = Math.min(i + 1, tr.t.length - 1);
      const o = tr.offset;
      mesh.position.set(
        at.x + o[3 * i] + f * (o[3 * i1] - o[3 * i]),
        at.y + o[3 * i + 1] + f * (o[3 * i1 + 1] - o[3 * i + 1]),
        at.z + o[3 * i + 2] + f * (o[3 * i1 + 2] - o[3 * i + 2]));
      const r = tr.rotation;
      if (r) {
        qa.fromArray(r, 4 * i).normalize();
        qb.fromArray(r, 4 * i1).normalize();
        mesh.quaternion.slerpQuaternions(qa, qb, f).normalize().multiply(rest);
      }
    });
  }
  // Closest approaches: each shown around its moment, fully within APPROACH_HOLD_S of it and
  // fading out over APPROACH_FADE_S more, so a replay does not carry marks of other moments.
  const APPROACH_HOLD_S = 0.25, APPROACH_FADE_S = 0.25;
  const approaches = data.approaches.map((a) => {
    const g = new T.Group();
    const materials = [];
    const mat = (M) => { const m = new M({ color: 0xff3b30, depthTest: false, transparent: true }); materials.push(m); return m; };
    const line = new T.Mesh(tubes([[v3(a.a), v3(a.b)]]), mat(T.MeshBasicMaterial));
    line.renderOrder = 3;
    g.add(line);
    [a.a, a.b].forEach((p) => {
      const ball = new T.Mesh(new T.SphereGeometry(marker * 0.6, 12, 8), mat(T.MeshBasicMaterial));
      ball.renderOrder = 3;
      ball.position.copy(v3(p));
      g.add(ball);
    });
    group('approaches').add(g);
    return { a, g, materials, weight: 1 };
  });
  let approachesAlways = false;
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
  skeletons.forEach(({ s }) => { t0 = Math.min(t0, s.t[0]); t1 = Math.max(t1, s.t[s.t.length - 1]); });
  tracked.forEach(({ s }) => { t0 = Math.min(t0, s.track.t[0]); t1 = Math.max(t1, s.track.t[s.track.t.length - 1]); });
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
  meshErrors.forEach((n) => legend.appendChild(el('p', {}, 'mesh not drawn: ' + n + '; its links are capsules')));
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
  if (skeletons.length) toggle('show-skeletons', 'bodies drawn from their parts', () => [group('skeletons')], true);
  if (data.goals.length) toggle('show-goals', 'goals', () => [group('goals')], true);
  if (data.volumes.length) toggle('show-volumes', 'volumes', () => [group('volumes')], true);
  if (data.solids.length) toggle('show-solids', 'objects', () => [group('solids')], true);
  if (data.approaches.length) toggle('show-approaches', 'closest approach', () => [group('approaches')], true);
  if (data.approaches.length) {
    const box = el('input', { type: 'checkbox', id: 'show-approaches-always' });
    box.addEventListener('change', () => { approachesAlways = box.checked; dirty = true; });
    const l = el('label');
    l.appendChild(box);
    l.appendChild(document.createTextNode(' all approaches, at all times'));
    show.appendChild(l);
  }
  [...layers].filter((l) => l !== 'executed').forEach((l, k) =>
    toggle('show-layer-' + k, l + ' (translucent)', () => [group('layer:' + l)], true));
  legend.appendChild(show);
  const entries = data.robots.length + data.paths.length + data.goals.length + data.volumes.length
    + data.solids.length + data.approaches.length + skeletons.length;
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
  data.robots.forEach((r) => item(r.colour || '#b8c4d6', 'robot: ' + r.name + ' (' + r.joints.length + ' joints'
    + (r.visuals ? ', ' + r.visuals.length + ' visuals' : '') + ')'));
  [...layers].filter((l) => l !== 'executed').forEach((l) => item('#7fa8ff', l));
  data.paths.forEach((p) => item(p.colour, p.label + (p.dashed ? ' (dashed)' : '')));
  skeletons.forEach(({ s }) => item(s.colour, s.label));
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
    moveSkeletons(now);
    showApproaches(now);
    moveSolids(now);
    if (document.activeElement !== slider) slider.value = String(t1 > t0 ? Math.round(1000 * (now - t0) / (t1 - t0)) : 0);
    clock.textContent = live
      ? (live.connected ? 'live, ' + live.received + ' received' : 'live: connecting')
      : now.toFixed(2) + ' / ' + t1.toFixed(2) + ' s';
  }
  // Without a timeline (or with the switch on) every approach shows.
  function showApproaches(t) {
    approaches.forEach((x) => {
      const off = Math.abs(t - x.a.t) - APPROACH_HOLD_S;
      x.weight = approachesAlways || !(t1 > t0) || off <= 0 ? 1 : Math.max(0, 1 - off / APPROACH_FADE_S);
      x.g.visible = x.weight > 0;
      x.materials.forEach((m) => { m.opacity = x.weight; });
    });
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
    // Each visual of a copy, as three.js placed it: its world bounding box (from the vertices)
    // and how its materials draw.
    visuals: (ri, layer) => {
      const inst = instances.find((i) => i.ri === ri && i.layer === (layer || 'executed'));
      scene.updateMatrixWorld(true);
      return inst.visuals.map(({ v, node }) => {
        const box = new T.Box3().setFromObject(node, true);
        const mats = [];
        node.traverse((o) => { if (o.isMesh) mats.push(...[].concat(o.material)); });
        return {
          link: v.link, kind: v.geometry.kind, min: box.min.toArray(), max: box.max.toArray(),
          opacity: Math.max(...mats.map((m) => m.opacity)), transparent: mats.every((m) => m.transparent),
          colours: mats.map((m) => '#' + m.color.getHexString(T.SRGBColorSpace)),
        };
      });
    },
    meshErrors,
    // Each skeleton's points now, as three.js placed them.
    skeletons: () => skeletons.map((x) => ({ label: x.s.label, points: x.balls.map((b) => b.position.toArray()) })),
    // Each solid's world box now, as three.js placed it.
    solids: () => {
      scene.updateMatrixWorld(true);
      return group('solids').children.map((m, i) => {
        const box = new T.Box3().setFromObject(m, true);
        const tr = tracked.find((x) => x.mesh === m);
        // The turn drawn: the mesh's orientation less its own (x, y, z, w).
        const turn = tr ? m.quaternion.clone().multiply(tr.rest.clone().invert()).toArray() : [0, 0, 0, 1];
        return { label: data.solids[i].label, min: box.min.toArray(), max: box.max.toArray(), rotation: turn };
      });
    },
    // Each closest approach: how strongly it is drawn now (0: hidden, 1: fully).
    approaches: () => approaches.map((x) => ({ label: x.a.label, t: x.a.t, weight: x.weight, visible: x.g.visible })),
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
