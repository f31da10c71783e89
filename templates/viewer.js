/* Parallax report: the 3D viewer (issue 15).  Copied into out/<name>/viewer/ by
 * compiler/viewer.py, which also writes viewer/data.js (window.PARALLAX_VIEWER) beside it.
 *
 * The camera is the compiler's (../shared/geometry.md, viewing.md): the canvas is the plate-
 * anchored picture of direction d(az, el), canvas point (u, v) in [-1/2, 1/2]^2 the anchor-plane
 * point (cx + u sx / zoom, cy + v sy / zoom, base), seen along -d (orthographic) or from the
 * near eye E = c + D d (each canvas point on the line from E through its anchor point).  Both
 * are written as one projection matrix: right = (sx, 0, 0) and up = (0, sy, 0) are not
 * perpendicular to d, so no stock three.js camera gives this framing.  The overcast sky's
 * irradiance E is baked per vertex by the compiler; lit colour = encode(decode(colour) * E).
 *
 * Controls: a button per view (that view exactly), near eye and sky toggles, a sweep slider
 * through the views, drag (or the arrow keys) to orbit, shift+drag (or right drag) to pan,
 * wheel (or + and -) to zoom, double-click (or Home) to return to the view.  window.parallaxViewer exposes the state for tests.
 */
(function () {
  "use strict";

  var root = document.getElementById("viewer");
  if (!root) { return; }
  var status = document.getElementById("viewer-status");
  var api = { ready: false, started: false, frames: 0, firstFrameMs: null, error: null };
  window.parallaxViewer = api;

  function fail(text) {
    api.error = text;
    status.textContent = text;
    root.setAttribute("data-ready", "error");
  }

  // three.js and the design's data (megabytes for large designs) load only when the viewer
  // comes into sight, or when api.start() is called
  function load(src, next) {
    var s = document.createElement("script");
    s.src = src;
    s.onload = next;
    s.onerror = function () { fail("The 3D preview could not load " + src + "."); };
    document.body.appendChild(s);
  }
  api.start = function () {
    if (api.started) { return; }
    api.started = true;
    status.textContent = "Loading the 3D preview\u2026";
    load(root.getAttribute("data-three"), function () { load(root.getAttribute("data-data"), start); });
  };
  if ("IntersectionObserver" in window) {
    new window.IntersectionObserver(function (entries, observer) {
      if (entries.some(function (e) { return e.isIntersecting; })) { observer.disconnect(); api.start(); }
    }, { rootMargin: "200px" }).observe(root);
  } else {
    api.start();
  }

  function start() {
    var data = window.PARALLAX_VIEWER;
    if (!data || !window.THREE) { fail("The 3D preview could not load its files (viewer/)."); return; }
    var canvas = document.getElementById("viewer-canvas");
    var gl = null;
    try {
      var attrs = { antialias: true, preserveDrawingBuffer: true, alpha: false, depth: true,
                    premultipliedAlpha: false };
      gl = canvas.getContext("webgl", attrs) || canvas.getContext("experimental-webgl", attrs);
    } catch (e) { gl = null; }
    if (!gl) { fail("This browser has no WebGL: the 3D preview cannot be shown."); return; }

    var THREE = window.THREE;
    var plate = data.plate;
    var views = data.views;
    var DEG = Math.PI / 180;

    function bytes(text) {
      var bin = window.atob(text);
      var out = new Uint8Array(bin.length);
      for (var i = 0; i < bin.length; i++) { out[i] = bin.charCodeAt(i); }
      return out;
    }

    // ---------------------------------------------------------------- geometry from the quads
    // compiler/viewer.py made the triangles (each face's own vertices, no T-junctions, so no
    // cracks) and packed them quad by quad (viewer.pack): expand to three.js's buffers
    function buildGeometry() {
      var runs = new Uint16Array(bytes(data.runs).buffer), color = bytes(data.color);
      var xy = new Uint16Array(bytes(data.xy).buffer), z = new Float32Array(bytes(data.z).buffer);
      var tri = new Uint16Array(bytes(data.tri).buffer);
      var nv = data.vertices, unit = data.unit, dy = data.dy;
      var pos = new Float32Array(3 * nv), col = new Uint8Array(3 * nv);
      var idx = new Uint32Array(3 * data.triangles);
      var v = 0, t = 0;
      for (var r = 0; r < data.quads; r++) {
        var first = v, last = v + runs[2 * r], end = t + 3 * runs[2 * r + 1];
        for (; v < last; v++) {
          pos[3 * v] = xy[2 * v] * unit; pos[3 * v + 1] = xy[2 * v + 1] * unit + dy; pos[3 * v + 2] = z[v];
          col[3 * v] = color[3 * r]; col[3 * v + 1] = color[3 * r + 1]; col[3 * v + 2] = color[3 * r + 2];
        }
        for (; t < end; t++) { idx[t] = first + tri[t]; }
      }
      var geo = new THREE.BufferGeometry();
      geo.setAttribute("position", new THREE.BufferAttribute(pos, 3));
      geo.setAttribute("rgb", new THREE.BufferAttribute(col, 3, true));
      geo.setAttribute("sky", new THREE.BufferAttribute(new Uint16Array(bytes(data.sky).buffer), 1, true));
      geo.setIndex(new THREE.BufferAttribute(idx, 1));
      return geo;
    }

    var material = new THREE.ShaderMaterial({
      uniforms: { lit: { value: 0.0 } },
      side: THREE.DoubleSide,
      vertexShader: [
        "attribute vec3 rgb;",
        "attribute float sky;",
        "varying vec3 vRgb;",
        "varying float vSky;",
        "void main() {",
        "  vRgb = rgb;",
        "  vSky = sky;",
        "  gl_Position = projectionMatrix * modelViewMatrix * vec4(position, 1.0);",
        "}"
      ].join("\n"),
      fragmentShader: [
        "uniform float lit;",
        "varying vec3 vRgb;",
        "varying float vSky;",
        // IEC 61966-2-1, as compiler/color.py
        "vec3 decode(vec3 c) {",
        "  return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(0.04045, c));",
        "}",
        "vec3 encode(vec3 c) {",
        "  c = max(c, vec3(0.0));",
        "  return mix(12.92 * c, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, c));",
        "}",
        "void main() {",
        "  vec3 c = lit > 0.5 ? encode(decode(vRgb) * vSky) : vRgb;",
        "  gl_FragColor = vec4(c, 1.0);",
        "}"
      ].join("\n")
    });

    var renderer, scene, camera;
    try {
      renderer = new THREE.WebGLRenderer({ canvas: canvas, context: gl, antialias: true,
                                           preserveDrawingBuffer: true });
      renderer.setClearColor(0xe8e8e8, 1);
      renderer.sortObjects = false;
      scene = new THREE.Scene();
      var mesh = new THREE.Mesh(buildGeometry(), material);
      mesh.frustumCulled = false;
      scene.add(mesh);
      camera = new THREE.Camera();  // identity pose: the projection matrix does everything
    } catch (e) {
      fail("The 3D preview failed to start: " + e.message);
      return;
    }

    // ---------------------------------------------------------------- the compiler's cameras
    var sx = plate.size_x, sy = plate.size_y, base = plate.base, top = base + plate.h_max;
    var state = { az: views.length ? views[0].azimuth : 270, el: views.length ? views[0].elevation : 45,
                  near: false, lit: false, zoom: 1, cx: sx / 2, cy: sy / 2, view: views.length ? 0 : -1,
                  last: 0 };

    function direction(az, el) {
      var a = az * DEG, e = el * DEG;
      return [Math.cos(e) * Math.cos(a), Math.cos(e) * Math.sin(a), Math.sin(e)];
    }

    // Row-major 4x4 of the plate-anchored orthographic camera along d: the anchor point of X is
    // X - (X.z - base) d / d.z; depth is -X.d (the viewer's side is nearer).
    function orthoMatrix(d) {
      var kx = 2 * state.zoom / sx, ky = 2 * state.zoom / sy;
      var px = d[0] / d[2], py = d[1] / d[2];
      var lo = Infinity, hi = -Infinity;
      [0, sx].forEach(function (x) { [0, sy].forEach(function (y) { [0, top].forEach(function (z) {
        var s = x * d[0] + y * d[1] + z * d[2];
        lo = Math.min(lo, s); hi = Math.max(hi, s);
      }); }); });
      var mid = 0.5 * (lo + hi), half = 0.5 * (hi - lo) * 1.02 + 1e-3;
      return [kx, 0, -kx * px, kx * (base * px - state.cx),
              0, ky, -ky * py, ky * (base * py - state.cy),
              -d[0] / half, -d[1] / half, -d[2] / half, mid / half,
              0, 0, 0, 1];
    }

    // The near eye E = c + D d: X's anchor point is E + (X - E)(E.z - base)/(E.z - X.z), so
    // w = E.z - X.z and depth is a - g / w (nearer = smaller w), between the plate's top and z = 0.
    function nearMatrix(d, dist) {
      var ex = sx / 2 + dist * d[0], ey = sy / 2 + dist * d[1], ez = base + dist * d[2];
      var kx = 2 * state.zoom / sx, ky = 2 * state.zoom / sy, h = ez - base;
      var wn = Math.max(0.98 * (ez - top), 1e-3 * h), wf = 1.02 * ez;
      var g = 2 / (1 / wn - 1 / wf), a = 1 + g / wf;
      return [kx * h, 0, kx * (state.cx - ex), kx * (ex * base - state.cx * ez),
              0, ky * h, ky * (state.cy - ey), ky * (ey * base - state.cy * ez),
              0, 0, -a, a * ez - g,
              0, 0, -1, ez];
    }

    // ---------------------------------------------------------------- page elements
    var buttons = Array.prototype.slice.call(root.querySelectorAll("button[data-view]"));
    var nearBox = document.getElementById("viewer-near");
    var litBox = document.getElementById("viewer-lit");
    var sweep = document.getElementById("viewer-sweep");
    var targetImg = document.getElementById("viewer-target");
    var renderImg = document.getElementById("viewer-render");
    var renderCap = document.getElementById("viewer-render-caption");
    var targetCap = document.getElementById("viewer-target-caption");
    var MAX_CSS = 512;

    function sizeCanvas(k) {
      var v = views[k];
      // a whole number of canvas pixels per view pixel, when the view is smaller than the canvas
      var big = Math.max(v.width, v.height);
      var s = big > MAX_CSS ? MAX_CSS / big : Math.floor(MAX_CSS / big);
      var w = Math.max(1, Math.round(v.width * s)), h = Math.max(1, Math.round(v.height * s));
      var ratio = window.devicePixelRatio || 1;
      canvas.style.width = w + "px";
      canvas.style.height = h + "px";
      if (canvas.width !== Math.round(w * ratio) || canvas.height !== Math.round(h * ratio)) {
        canvas.width = Math.round(w * ratio);
        canvas.height = Math.round(h * ratio);
      }
      renderer.setViewport(0, 0, canvas.width, canvas.height);
    }

    function fmt(x) { return (Math.round(x * 10) / 10).toString(); }

    function describe() {
      var where = state.view >= 0 ? "view " + views[state.view].name + " exactly"
                                  : "free camera (nearest view " + views[state.last].name + ")";
      var eye = state.near && data.distance_mm !== null
        ? "near eye at " + data.distance_mm + " mm" : "orthographic";
      var light = state.lit ? "overcast sky" : "flat colours";
      var zoom = state.zoom !== 1 || state.cx !== sx / 2 || state.cy !== sy / 2
        ? ", zoom " + fmt(state.zoom) : "";
      status.textContent = where + ": azimuth " + fmt(state.az) + "\u00b0, elevation " +
        fmt(state.el) + "\u00b0, " + eye + ", " + light + zoom + ".";
    }

    // each view button carries the links of its target and renders (data-target, data-ideal, ...)
    function link(k, kind) {
      var b = buttons.filter(function (e) { return Number(e.getAttribute("data-view")) === k; })[0];
      return b ? b.getAttribute("data-" + kind) : null;
    }

    function syncSide() {
      var v = views[state.last];
      var kind = state.lit ? "lit" : (state.near ? "persp" : "ideal");
      var target = link(state.last, "target");
      if (targetImg && target) { targetImg.src = target; }
      if (targetCap) { targetCap.textContent = "target of " + v.name; }
      if (renderImg) {
        var src = link(state.last, kind);
        renderImg.style.visibility = src ? "visible" : "hidden";
        if (src) { renderImg.src = src; }
        var what = kind === "ideal" ? "ideal (orthographic, flat)" :
          (kind === "persp" ? "persp (near eye, flat)" : "lit (near eye, overcast sky)");
        renderCap.textContent = "compiler's " + what + " render of " + v.name;
      }
      buttons.forEach(function (b) {
        b.setAttribute("aria-pressed", String(Number(b.getAttribute("data-view")) === state.view));
      });
    }

    var pending = false;
    function draw() {
      pending = false;
      var d = direction(state.az, state.el);
      var m = state.near && data.distance_mm !== null ? nearMatrix(d, data.distance_mm) : orthoMatrix(d);
      camera.projectionMatrix.set.apply(camera.projectionMatrix, m);
      camera.projectionMatrixInverse.getInverse(camera.projectionMatrix);
      material.uniforms.lit.value = state.lit ? 1.0 : 0.0;
      renderer.render(scene, camera);
      api.frames += 1;
      if (api.frames === 1) {
        window.requestAnimationFrame(function () {  // the first frame is on the screen
          api.firstFrameMs = window.performance.now();
          api.ready = true;
          root.setAttribute("data-ready", "1");
        });
      }
      describe();
    }
    function redraw() {
      if (!pending) { pending = true; window.requestAnimationFrame(draw); }
    }

    // ---------------------------------------------------------------- controls
    function show(k) {
      var v = views[k];
      state.view = k; state.last = k;
      state.az = v.azimuth; state.el = v.elevation;
      state.zoom = 1; state.cx = sx / 2; state.cy = sy / 2;
      if (sweep) { sweep.value = String(100 * k); }
      sizeCanvas(k);
      syncSide();
      redraw();
    }

    function sweepTo(pos) {
      var n = views.length, k = Math.min(Math.floor(pos / 100), n - 1), t = pos / 100 - k;
      if (n === 0) { return; }
      var a = views[k], b = views[(k + 1) % n];
      var da = n === 1 ? 360 : ((b.azimuth - a.azimuth) % 360 + 360) % 360;
      if (n > 1 && da > 180) { da -= 360; }
      if (t === 0) { show(k); return; }
      state.view = -1; state.last = t < 0.5 ? k : (k + 1) % n;
      state.az = a.azimuth + da * t; state.el = a.elevation + (b.elevation - a.elevation) * t;
      syncSide();
      redraw();
    }

    buttons.forEach(function (b) {
      b.addEventListener("click", function () { show(Number(b.getAttribute("data-view"))); });
    });
    if (nearBox) {
      nearBox.addEventListener("change", function () { state.near = nearBox.checked; syncSide(); redraw(); });
    }
    if (litBox) {
      litBox.addEventListener("change", function () { state.lit = litBox.checked; syncSide(); redraw(); });
    }
    if (sweep) { sweep.addEventListener("input", function () { sweepTo(Number(sweep.value)); }); }
    var reset = document.getElementById("viewer-reset");
    if (reset) { reset.addEventListener("click", function () { show(state.last); }); }

    var drag = null;
    canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
    canvas.addEventListener("pointerdown", function (e) {
      drag = { x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2 };
      canvas.setPointerCapture(e.pointerId);
    });
    canvas.addEventListener("pointermove", function (e) {
      if (!drag) { return; }
      var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
      drag.x = e.clientX; drag.y = e.clientY;
      var rect = canvas.getBoundingClientRect();
      if (drag.pan) {
        state.cx -= dx * sx / state.zoom / rect.width;
        state.cy += dy * sy / state.zoom / rect.height;
      } else {
        state.az = ((state.az - 0.5 * dx) % 360 + 360) % 360;
        state.el = Math.min(90, Math.max(1, state.el + 0.3 * dy));
      }
      if (state.view >= 0) { state.view = -1; syncSide(); }
      redraw();
    });
    function endDrag() { drag = null; }
    canvas.addEventListener("pointerup", endDrag);
    canvas.addEventListener("pointercancel", endDrag);
    canvas.addEventListener("wheel", function (e) {
      e.preventDefault();
      state.zoom = Math.min(40, Math.max(0.2, state.zoom * Math.exp(-0.0015 * e.deltaY)));
      if (state.view >= 0) { state.view = -1; syncSide(); }
      redraw();
    }, { passive: false });
    canvas.addEventListener("dblclick", function () { show(state.last); });
    // the keyboard: arrows orbit, + and - zoom, Home returns to the view
    canvas.addEventListener("keydown", function (e) {
      var keys = { ArrowLeft: [5, 0, 1], ArrowRight: [-5, 0, 1], ArrowUp: [0, 5, 1],
                   ArrowDown: [0, -5, 1], "+": [0, 0, 1.25], "=": [0, 0, 1.25], "-": [0, 0, 0.8] };
      if (e.key === "Home") { e.preventDefault(); show(state.last); return; }
      var k = keys[e.key];
      if (!k) { return; }
      e.preventDefault();
      state.az = ((state.az + k[0]) % 360 + 360) % 360;
      state.el = Math.min(90, Math.max(1, state.el + k[1]));
      state.zoom = Math.min(40, Math.max(0.2, state.zoom * k[2]));
      if (state.view >= 0) { state.view = -1; syncSide(); }
      redraw();
    });

    api.state = state;
    api.show = show;
    api.sweepTo = sweepTo;
    api.set = function (opts) {
      if ("near" in opts && nearBox) { nearBox.checked = Boolean(opts.near); state.near = nearBox.checked; }
      if ("lit" in opts && litBox) { litBox.checked = Boolean(opts.lit); state.lit = litBox.checked; }
      syncSide();
      redraw();
    };
    // one frame from now, after every pending redraw
    api.frame = function () {
      return new Promise(function (resolve) {
        window.requestAnimationFrame(function () { window.requestAnimationFrame(function () { resolve(api.frames); }); });
      });
    };

    if (views.length) { show(0); } else { redraw(); }
  }
})();
