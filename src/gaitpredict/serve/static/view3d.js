// The 3D playback: a small WebGL renderer of the model's primitive geoms (sphere, capsule, box and the
// floor plane), posed per frame from the positions and rotation matrices the server computed with MuJoCo.
// No scene graph and no third-party code: one shader, three unit meshes, one draw call per primitive.
"use strict";

const View3D = (() => {
  const VS = `
    attribute vec3 aPos; attribute vec3 aNormal;
    uniform mat4 uViewProj; uniform mat3 uRot; uniform vec3 uScale; uniform vec3 uOffset; uniform vec3 uCentre;
    varying vec3 vNormal; varying vec3 vWorld;
    void main() {
      vec3 local = aPos * uScale + uOffset;
      vWorld = uCentre + uRot * local;
      vNormal = normalize(uRot * (aNormal / uScale));
      gl_Position = uViewProj * vec4(vWorld, 1.0);
    }`;
  const FS = `
    precision mediump float;
    uniform vec3 uColour; uniform vec3 uLight; uniform float uChecker; uniform float uAlpha;
    varying vec3 vNormal; varying vec3 vWorld;
    void main() {
      vec3 c = uColour;
      if (uChecker > 0.5) {
        float k = mod(floor(vWorld.x * 2.0) + floor(vWorld.z * 2.0), 2.0);
        c = mix(vec3(0.80, 0.82, 0.85), vec3(0.68, 0.71, 0.75), k);
      }
      float d = abs(dot(normalize(vNormal), uLight));
      gl_FragColor = vec4(c * (0.35 + 0.65 * d), uAlpha);
    }`;

  function mesh(gl, positions, normals, indices) {
    const buf = (data, target) => {
      const b = gl.createBuffer(); gl.bindBuffer(target, b); gl.bufferData(target, data, gl.STATIC_DRAW); return b;
    };
    return { pos: buf(new Float32Array(positions), gl.ARRAY_BUFFER), nrm: buf(new Float32Array(normals), gl.ARRAY_BUFFER),
             idx: buf(new Uint16Array(indices), gl.ELEMENT_ARRAY_BUFFER), count: indices.length };
  }

  function sphere(gl, nu = 18, nv = 12) {
    const p = [], n = [], ix = [];
    for (let j = 0; j <= nv; j++) {
      const v = Math.PI * j / nv;
      for (let i = 0; i <= nu; i++) {
        const u = 2 * Math.PI * i / nu, x = Math.sin(v) * Math.cos(u), y = Math.sin(v) * Math.sin(u), z = Math.cos(v);
        p.push(x, y, z); n.push(x, y, z);
      }
    }
    for (let j = 0; j < nv; j++) for (let i = 0; i < nu; i++) {
      const a = j * (nu + 1) + i, b = a + nu + 1;
      ix.push(a, b, a + 1, b, b + 1, a + 1);
    }
    return mesh(gl, p, n, ix);
  }

  function cylinder(gl, nu = 18) {  // radius 1, from z = -1 to 1, open ends (capsules close them with spheres)
    const p = [], n = [], ix = [];
    for (let i = 0; i <= nu; i++) {
      const u = 2 * Math.PI * i / nu, x = Math.cos(u), y = Math.sin(u);
      p.push(x, y, -1, x, y, 1); n.push(x, y, 0, x, y, 0);
    }
    for (let i = 0; i < nu; i++) { const a = 2 * i; ix.push(a, a + 2, a + 1, a + 1, a + 2, a + 3); }
    return mesh(gl, p, n, ix);
  }

  function box(gl) {  // the cube [-1, 1]^3
    const p = [], n = [], ix = [];
    for (let axis = 0; axis < 3; axis++) for (const s of [-1, 1]) {
      const base = p.length / 3, u = (axis + 1) % 3, v = (axis + 2) % 3;
      for (const [a, b] of [[-1, -1], [1, -1], [1, 1], [-1, 1]]) {
        const q = [0, 0, 0], m = [0, 0, 0];
        q[axis] = s; q[u] = a; q[v] = b; m[axis] = s;
        p.push(...q); n.push(...m);
      }
      ix.push(base, base + 1, base + 2, base, base + 2, base + 3);
    }
    return mesh(gl, p, n, ix);
  }

  function perspective(fovy, aspect, near, far) {
    const f = 1 / Math.tan(fovy / 2), nf = 1 / (near - far);
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0];
  }
  function lookAt(eye, target, up) {
    const sub = (a, b) => a.map((x, i) => x - b[i]);
    const norm = (a) => { const l = Math.hypot(...a) || 1; return a.map((x) => x / l); };
    const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
    const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    const z = norm(sub(eye, target)), x = norm(cross(up, z)), y = cross(z, x);
    return [x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0, -dot(x, eye), -dot(y, eye), -dot(z, eye), 1];
  }
  function multiply(a, b) {  // column-major 4x4: a * b
    const o = new Array(16).fill(0);
    for (let c = 0; c < 4; c++) for (let r = 0; r < 4; r++) for (let k = 0; k < 4; k++) o[c * 4 + r] += a[k * 4 + r] * b[c * 4 + k];
    return o;
  }

  function decode(b64) {
    const bin = atob(b64), bytes = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) bytes[i] = bin.charCodeAt(i);
    return new Float32Array(bytes.buffer);
  }

  class Viewer {
    constructor(canvas) {
      this.canvas = canvas;
      const gl = canvas.getContext("webgl", { antialias: true, preserveDrawingBuffer: true });
      if (!gl) throw new Error("WebGL is not available in this browser");
      this.gl = gl;
      const sh = (type, src) => {
        const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
        if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
        return s;
      };
      const prog = gl.createProgram();
      gl.attachShader(prog, sh(gl.VERTEX_SHADER, VS)); gl.attachShader(prog, sh(gl.FRAGMENT_SHADER, FS));
      gl.linkProgram(prog);
      this.prog = prog;
      this.loc = {};
      for (const u of ["uViewProj", "uRot", "uScale", "uOffset", "uCentre", "uColour", "uLight", "uChecker", "uAlpha"])
        this.loc[u] = gl.getUniformLocation(prog, u);
      this.aPos = gl.getAttribLocation(prog, "aPos"); this.aNormal = gl.getAttribLocation(prog, "aNormal");
      this.meshes = { sphere: sphere(gl), cylinder: cylinder(gl), box: box(gl) };
      this.actors = []; this.frame = 0; this.frames = 0; this.fps = 30; this.playing = true;
      this.azimuth = 0.95; this.elevation = 0.22; this.distance = 4.2; this.lastTime = null;
      this.onframe = null;
      this._drag(canvas);
      requestAnimationFrame((t) => this._tick(t));
    }

    _drag(canvas) {
      let last = null;
      canvas.addEventListener("pointerdown", (e) => { last = [e.clientX, e.clientY]; canvas.setPointerCapture(e.pointerId); });
      canvas.addEventListener("pointerup", () => { last = null; });
      canvas.addEventListener("pointermove", (e) => {
        if (!last) return;
        this.azimuth += (e.clientX - last[0]) * 0.01;
        this.elevation = Math.max(-0.2, Math.min(1.4, this.elevation + (e.clientY - last[1]) * 0.01));
        last = [e.clientX, e.clientY];
        this.draw();
      });
      canvas.addEventListener("wheel", (e) => {
        e.preventDefault();
        this.distance = Math.max(1.0, Math.min(15, this.distance * Math.exp(e.deltaY * 0.001)));
        this.draw();
      }, { passive: false });
    }

    // actors: [{label, colour: [r, g, b], scene (from /api/runs/ID/scene), track: "prediction" | "reference"}]
    setActors(actors) {
      this.actors = actors.map((a) => ({ ...a, data: decode(a.scene.tracks[a.track]), geoms: a.scene.geoms }));
      this.frames = Math.max(0, ...this.actors.map((a) => a.data.length / (a.geoms.length * 12)));
      this.fps = actors.length ? actors[0].scene.fps : 30;
      this.frame = 0;
      this.draw();
    }

    seek(f) { this.frame = Math.max(0, Math.min(this.frames - 1, f)); this.draw(); }

    _tick(t) {
      if (this.playing && this.frames > 0) {
        if (this.lastTime !== null) this.frame = (this.frame + (t - this.lastTime) * this.fps / 1000) % this.frames;
        this.draw();
        if (this.onframe) this.onframe(Math.floor(this.frame), this.frames);
      }
      this.lastTime = t;
      requestAnimationFrame((t2) => this._tick(t2));
    }

    _pose(actor, g, f) {
      const n = actor.geoms.length, frames = actor.data.length / (n * 12);
      const o = (Math.min(f, frames - 1) * n + g) * 12, d = actor.data;
      // MuJoCo's xmat is row-major; WebGL's mat3 uniform is column-major: transpose.
      const R = [d[o + 3], d[o + 6], d[o + 9], d[o + 4], d[o + 7], d[o + 10], d[o + 5], d[o + 8], d[o + 11]];
      return { p: [d[o], d[o + 1], d[o + 2]], R };
    }

    _target(f) {  // the camera frames the prediction and its reference (the first two actors' pelvis, their first geom)
      if (!this.actors.length) return { at: [0, 0.9, 0], spread: 0 };
      const ps = this.actors.slice(0, 2).map((a) => this._pose(a, a.geoms.findIndex((g) => g.type !== "plane"), f).p);
      const q = ps[ps.length - 1];
      return { at: [(ps[0][0] + q[0]) / 2, 0.9, (ps[0][2] + q[2]) / 2], spread: Math.hypot(ps[0][0] - q[0], ps[0][2] - q[2]) };
    }

    draw() {
      const gl = this.gl, c = this.canvas;
      const w = c.clientWidth | 0, h = c.clientHeight | 0;
      if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
      gl.viewport(0, 0, c.width, c.height);
      gl.clearColor(0.96, 0.97, 0.98, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
      gl.enable(gl.DEPTH_TEST);
      gl.useProgram(this.prog);
      const f = Math.floor(this.frame), framing = this._target(f), target = framing.at;
      const dist = this.distance + 0.7 * framing.spread;  // both walkers stay in view as they drift apart
      const eye = [target[0] + dist * Math.cos(this.elevation) * Math.sin(this.azimuth),
                   target[1] + dist * Math.sin(this.elevation),
                   target[2] + dist * Math.cos(this.elevation) * Math.cos(this.azimuth)];
      const vp = multiply(perspective(0.8, c.width / Math.max(c.height, 1), 0.05, 100), lookAt(eye, target, [0, 1, 0]));
      gl.uniformMatrix4fv(this.loc.uViewProj, false, new Float32Array(vp));
      const l = [eye[0] - target[0], eye[1] - target[1] + 2, eye[2] - target[2]], ll = Math.hypot(...l);
      gl.uniform3fv(this.loc.uLight, l.map((x) => x / ll));
      // the floor: a 40 m square about the camera's target, checkered
      this._prim("box", [target[0], -0.01, target[2]], [1, 0, 0, 0, 1, 0, 0, 0, 1], [20, 0.01, 20], [0, 0, 0], [1, 1, 1], 1, 1);
      for (const a of this.actors) {
        a.geoms.forEach((g, i) => {
          if (g.type === "plane") return;
          const { p, R } = this._pose(a, i, f), s = g.size, col = a.colour;
          if (g.type === "sphere") this._prim("sphere", p, R, [s[0], s[0], s[0]], [0, 0, 0], col);
          else if (g.type === "box") this._prim("box", p, R, [s[0], s[1], s[2]], [0, 0, 0], col);
          else if (g.type === "capsule") {
            this._prim("cylinder", p, R, [s[0], s[0], s[1]], [0, 0, 0], col);
            this._prim("sphere", p, R, [s[0], s[0], s[0]], [0, 0, s[1]], col);
            this._prim("sphere", p, R, [s[0], s[0], s[0]], [0, 0, -s[1]], col);
          }
        });
      }
    }

    _prim(kind, centre, R, scale, offset, colour, alpha = 1, checker = 0) {
      const gl = this.gl, m = this.meshes[kind], L = this.loc;
      gl.uniform3fv(L.uCentre, centre); gl.uniformMatrix3fv(L.uRot, false, new Float32Array(R));
      gl.uniform3fv(L.uScale, scale); gl.uniform3fv(L.uOffset, offset); gl.uniform3fv(L.uColour, colour);
      gl.uniform1f(L.uAlpha, alpha); gl.uniform1f(L.uChecker, checker);
      gl.bindBuffer(gl.ARRAY_BUFFER, m.pos); gl.enableVertexAttribArray(this.aPos);
      gl.vertexAttribPointer(this.aPos, 3, gl.FLOAT, false, 0, 0);
      gl.bindBuffer(gl.ARRAY_BUFFER, m.nrm); gl.enableVertexAttribArray(this.aNormal);
      gl.vertexAttribPointer(this.aNormal, 3, gl.FLOAT, false, 0, 0);
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, m.idx);
      gl.drawElements(gl.TRIANGLES, m.count, gl.UNSIGNED_SHORT, 0);
    }
  }
  return { Viewer };
})();
