/* stridelab participant pages: the choice page (fetch each video whole, play on demand, record
   every view event, confirm one choice) and the done page (redirect to the panel).

   No inline script is allowed by the Content-Security-Policy: the page hands its data over in
   data- attributes. Events are queued in localStorage, sent in batches, retried with backoff,
   and flushed with sendBeacon when the page is hidden; each carries a client-made id, so the
   server stores it once however often it is sent. */
(function () {
  // The page's strings in its language (app/i18n.py); English where a page has none.
  var STRINGS = (function () {
    var node = document.getElementById("strings");
    try { return node ? JSON.parse(node.textContent) : {}; } catch (e) { return {}; }
  })();
  function t(key, english) { return STRINGS[key] || english; }

  "use strict";

  var BATCH_MAX = 50;
  var FLUSH_DELAY_MS = 1500;
  var RETRY_MAX_MS = 30000;
  var LOAD_TRIES = 4;
  var BEACON_MAX_BYTES = 60000;

  function newId() {
    var bytes = new Uint8Array(16);
    window.crypto.getRandomValues(bytes);
    var out = "";
    for (var i = 0; i < bytes.length; i++) {
      out += (bytes[i] < 16 ? "0" : "") + bytes[i].toString(16);
    }
    return out;
  }

  // localStorage can be missing or throw (private modes, quotas); memory is the fallback.
  var memoryStore = {};
  function load(key, fallback) {
    try {
      var raw = window.localStorage.getItem(key);
      return raw === null ? fallback : JSON.parse(raw);
    } catch (e) {
      return Object.prototype.hasOwnProperty.call(memoryStore, key) ? memoryStore[key] : fallback;
    }
  }
  function save(key, value) {
    memoryStore[key] = value;
    try {
      window.localStorage.setItem(key, JSON.stringify(value));
    } catch (e) {
      /* memory only */
    }
  }

  function environment() {
    return {
      window_w: window.innerWidth,
      window_h: window.innerHeight,
      dpr: window.devicePixelRatio || 1
    };
  }

  // The display's refresh rate, from the median interval of 60 animation frames (a page in the
  // background gets none; then it stays unmeasured).
  var refreshHz = null;
  function measureRefresh() {
    if (!window.requestAnimationFrame) return;
    var stamps = [];
    function frame(ts) {
      stamps.push(ts);
      if (stamps.length <= 60) { window.requestAnimationFrame(frame); return; }
      var gaps = [];
      for (var i = 1; i < stamps.length; i++) gaps.push(stamps[i] - stamps[i - 1]);
      gaps.sort(function (a, b) { return a - b; });
      var median = gaps[Math.floor(gaps.length / 2)];
      if (median > 0) refreshHz = Math.round(10000 / median) / 10;
      // Said on the page too, so a test can wait for it before the events that report it.
      document.documentElement.setAttribute("data-refresh-hz", String(refreshHz));
    }
    window.requestAnimationFrame(frame);
  }

  function clientInfo() {
    var info = environment();
    info.refresh_hz = refreshHz;
    info.user_agent = String(navigator.userAgent || "").slice(0, 500);
    info.screen_w = window.screen ? window.screen.width : null;
    info.screen_h = window.screen ? window.screen.height : null;
    info.language = navigator.language || null;
    info.tz_offset_min = new Date().getTimezoneOffset();
    return info;
  }

  /* ---------------------------------------------------------------------------------------- */
  /* The event queue                                                                            */

  // A study's trials after the first keep their own queue (and say their trial in each batch),
  // so events still waiting from an earlier trial are sent for that trial.
  function EventQueue(apiBase, token, trialIndex) {
    this.url = apiBase + "/events";
    this.trialIndex = trialIndex === undefined ? null : trialIndex;
    this.key = "stridelab:" + token + ":events" + (this.trialIndex ? ":" + this.trialIndex : "");
    this.events = load(this.key, []);
    this.inFlight = false;
    this.timer = null;
    this.retryMs = 1000;
    this.idleWaiters = [];
  }

  EventQueue.prototype.push = function (type, position, mediaTimeS, details) {
    var event = {
      id: newId(),
      type: type,
      position: position === undefined ? null : position,
      media_time_s: mediaTimeS === undefined || mediaTimeS === null || !isFinite(mediaTimeS)
        ? null : mediaTimeS,
      client_ts_ms: Date.now(),
      details: details || {}
    };
    event.details.perf_ms = Math.round(performance.now() * 10) / 10;
    this.events.push(event);
    save(this.key, this.events);
    this.schedule(this.events.length >= BATCH_MAX ? 0 : FLUSH_DELAY_MS);
    return event;
  };

  EventQueue.prototype.schedule = function (delayMs) {
    if (this.timer !== null) {
      if (delayMs > 0) return;
      window.clearTimeout(this.timer);
    }
    var self = this;
    this.timer = window.setTimeout(function () {
      self.timer = null;
      self.flush();
    }, delayMs);
  };

  EventQueue.prototype.acknowledge = function (ids) {
    var sent = {};
    ids.forEach(function (id) { sent[id] = true; });
    this.events = this.events.filter(function (e) { return !sent[e.id]; });
    save(this.key, this.events);
  };

  EventQueue.prototype.notifyIdle = function () {
    if (this.inFlight || this.events.length > 0) return;
    var waiters = this.idleWaiters;
    this.idleWaiters = [];
    waiters.forEach(function (resolve) { resolve(true); });
  };

  EventQueue.prototype.flush = function () {
    if (this.inFlight || this.events.length === 0) {
      this.notifyIdle();
      return;
    }
    var self = this;
    var batch = this.events.slice(0, BATCH_MAX);
    var ids = batch.map(function (e) { return e.id; });
    this.inFlight = true;
    fetch(this.url, {
      method: "POST",
      headers: { "Content-Type": "application/json", "Accept": "application/json" },
      body: JSON.stringify(this.body(batch)),
      credentials: "same-origin",
      keepalive: true
    }).then(function (response) {
      self.inFlight = false;
      if (response.ok) {
        self.retryMs = 1000;
        self.acknowledge(ids);
        if (self.events.length > 0) self.schedule(0);
        else self.notifyIdle();
      } else if (response.status >= 400 && response.status < 500 && response.status !== 429) {
        // The server refused these events for good (malformed, unknown token): sending them
        // again cannot help, and keeping them would block every later event.
        if (window.console) console.warn("stridelab: events refused", response.status);
        self.acknowledge(ids);
        if (self.events.length > 0) self.schedule(0);
        else self.notifyIdle();
      } else {
        self.retryLater();
      }
    }, function () {
      self.inFlight = false;
      self.retryLater();
    });
  };

  EventQueue.prototype.retryLater = function () {
    var delay = this.retryMs;
    this.retryMs = Math.min(this.retryMs * 2, RETRY_MAX_MS);
    this.schedule(delay);
  };

  // Resolves true when every queued event is acknowledged, false after timeoutMs.
  EventQueue.prototype.drain = function (timeoutMs) {
    var self = this;
    return new Promise(function (resolve) {
      if (!self.inFlight && self.events.length === 0) {
        resolve(true);
        return;
      }
      self.idleWaiters.push(resolve);
      window.setTimeout(function () { resolve(false); }, timeoutMs);
      self.schedule(0);
    });
  };

  // Hand what is queued to the browser, which sends it even as the page goes away. The events
  // stay queued: without an answer we cannot know they arrived, and a resend is harmless.
  EventQueue.prototype.body = function (events) {
    var body = { events: events, client: clientInfo() };
    if (this.trialIndex !== null) body.trial_index = this.trialIndex;
    return body;
  };

  EventQueue.prototype.beacon = function () {
    if (!navigator.sendBeacon || this.events.length === 0) return;
    var chunk = [];
    var bytes = 0;
    var self = this;
    function send() {
      if (chunk.length === 0) return;
      var body = JSON.stringify(self.body(chunk));
      navigator.sendBeacon(self.url, new Blob([body], { type: "application/json" }));
      chunk = [];
      bytes = 0;
    }
    this.events.forEach(function (event) {
      var size = JSON.stringify(event).length;
      if (chunk.length >= BATCH_MAX || bytes + size > BEACON_MAX_BYTES) send();
      chunk.push(event);
      bytes += size;
    });
    send();
  };

  /* ---------------------------------------------------------------------------------------- */
  /* One video: fetched whole into a blob: URL, then playable                                   */

  function frameCounts(video) {
    if (typeof video.getVideoPlaybackQuality !== "function") return {};
    var q = video.getVideoPlaybackQuality();
    return { dropped_frames: q.droppedVideoFrames, total_frames: q.totalVideoFrames };
  }

  function VideoCard(card, page) {
    this.card = card;
    this.page = page;
    this.position = parseInt(card.getAttribute("data-position"), 10);
    this.label = card.getAttribute("data-label");
    this.src = card.getAttribute("data-src");
    this.video = card.querySelector("video");
    this.progress = card.querySelector(".load-progress");
    this.loadText = card.querySelector(".load-text");
    this.playButton = card.querySelector("button.play");
    this.radio = card.querySelector("input[name=choice]");
    this.rankSelect = card.querySelector("select.rank");
    this.ratingInputs = Array.prototype.slice.call(card.querySelectorAll("input.rating-input"));
    this.ready = false;
    this.lastTimeS = 0;
    this.pauseCause = null;
    this.replaying = false;
    this.wasEnded = false;
    this.seekTargetS = null;
    this.seekFromS = null;
    this.bind();
  }

  VideoCard.prototype.details = function (extra) {
    var d = environment();
    var v = this.video;
    d.displayed_w = v.clientWidth;
    d.displayed_h = v.clientHeight;
    d.native_w = v.videoWidth || null;
    d.native_h = v.videoHeight || null;
    // The size the experiment shows every video at (CSS px): what "displayed smaller" means.
    d.intended_w = parseInt(v.getAttribute("width"), 10) || null;
    d.intended_h = parseInt(v.getAttribute("height"), 10) || null;
    d.ready_state = v.readyState;
    d.playback_rate = v.playbackRate;
    var frames = frameCounts(v);
    for (var k in frames) d[k] = frames[k];
    if (extra) for (var j in extra) d[j] = extra[j];
    return d;
  };

  VideoCard.prototype.record = function (type, extra, mediaTimeS) {
    var t = mediaTimeS === undefined ? this.video.currentTime : mediaTimeS;
    this.page.queue.push(type, this.position, t, this.details(extra));
  };

  VideoCard.prototype.bind = function () {
    var self = this;
    var v = this.video;
    v.muted = true;
    v.defaultPlaybackRate = 1;
    v.addEventListener("play", function () {
      self.page.pauseOthers(self);
      self.record("play", self.page.clock ? { together: true } : null);
      self.playButton.textContent = t("pause", "Pause");
    });
    v.addEventListener("pause", function () {
      var cause = self.pauseCause;
      self.pauseCause = null;
      // The browser fires pause before ended; the ended event carries the end.
      if (!v.ended) self.record("pause", cause ? { cause: cause } : null);
      self.playButton.textContent = t("play", "Play");
    });
    v.addEventListener("ended", function () {
      self.wasEnded = true;
      self.record("ended");
      self.playButton.textContent = t("play_again", "Play again");
    });
    v.addEventListener("timeupdate", function () {
      if (!v.seeking) self.lastTimeS = v.currentTime;
    });
    v.addEventListener("seeking", function () {
      // Playing an ended video (button or native control) seeks it to 0 by itself.
      self.replaying = self.wasEnded && v.currentTime === 0;
      self.wasEnded = false;
      self.seekTargetS = v.currentTime;
      self.seekFromS = self.lastTimeS;
    });
    v.addEventListener("seeked", function () {
      var from = self.seekFromS === null ? self.lastTimeS : self.seekFromS;
      var extra = { from_s: Math.round(from * 1000) / 1000 };
      if (self.replaying) extra.cause = "replay"; // not the participant's own seek
      self.replaying = false;
      // The seek's target; by `seeked` a playing video has already moved on a little.
      self.record("seek", extra, self.seekTargetS === null ? undefined : self.seekTargetS);
      self.seekTargetS = null;
      self.seekFromS = null;
      self.lastTimeS = v.currentTime;
    });
    v.addEventListener("waiting", function () { self.record("waiting"); });
    v.addEventListener("ratechange", function () {
      self.record("ratechange", { rate: v.playbackRate });
      // The stimuli are timed at 30 fps; any other rate changes what is judged.
      if (v.playbackRate !== 1) v.playbackRate = 1;
    });
    v.addEventListener("volumechange", function () {
      if (!v.muted) v.muted = true;
    });
    this.playButton.addEventListener("click", function () {
      if (!self.ready) return;
      if (v.paused || v.ended) {
        var playing = v.play();
        if (playing && playing.catch) playing.catch(function () { /* reported by events */ });
      } else {
        v.pause();
      }
    });
    if (this.radio) {
      this.radio.addEventListener("change", function () {
        if (self.radio.checked) self.page.selected(self);
      });
    }
    if (this.rankSelect) {
      this.rankSelect.addEventListener("change", function () {
        self.page.answered(self, "rank", self.rankSelect.value ? parseInt(self.rankSelect.value, 10) : null);
      });
    }
    this.ratingInputs.forEach(function (input) {
      input.addEventListener("change", function () {
        if (input.checked) self.page.answered(self, "rating", parseInt(input.value, 10));
      });
    });
  };

  /* ---------------------------------------------------------------------------------------- */
  /* One clock for videos judged side by side: they start together, and when one ends all are   */
  /* restarted together, so neither a head start nor a loop seam can reveal the gait phase.     */
  /* Their largest clock gap is measured on every animation frame and reported per loop.        */

  var RESTART_WAIT_MS = 250;

  function SyncClock(page, button) {
    this.page = page;
    this.button = button;
    this.cards = page.cards;
    this.playing = false;
    this.loop = 0;
    this.maxDriftS = 0;
    this.startDriftS = null;
    this.restartTimer = null;
    var self = this;
    button.addEventListener("click", function () {
      if (self.playing) self.pause(); else self.start();
    });
    this.cards.forEach(function (card) {
      card.video.addEventListener("ended", function () { self.onEnded(); });
    });
  }

  SyncClock.prototype.enableWhenReady = function () {
    var ready = this.cards.every(function (c) { return c.ready; });
    this.button.disabled = !ready;
  };

  SyncClock.prototype.drift = function () {
    var times = this.cards.map(function (c) { return c.video.currentTime; });
    return Math.max.apply(null, times) - Math.min.apply(null, times);
  };

  SyncClock.prototype.sample = function () {
    if (!this.playing) return;
    var d = this.drift();
    if (this.startDriftS === null) this.startDriftS = d;
    if (d > this.maxDriftS) this.maxDriftS = d;
    var self = this;
    window.requestAnimationFrame(function () { self.sample(); });
  };

  SyncClock.prototype.report = function (why) {
    this.page.queue.push("sync", null, null, {
      drift_s: Math.round(this.maxDriftS * 10000) / 10000,
      start_drift_s: this.startDriftS === null ? null : Math.round(this.startDriftS * 10000) / 10000,
      loop: this.loop, videos: this.cards.length, cause: why
    });
    this.maxDriftS = 0;
  };

  SyncClock.prototype.start = function (fromZero) {
    var self = this;
    clearTimeout(this.restartTimer);
    var atEnd = this.cards.some(function (c) { return c.video.ended; });
    if (fromZero || atEnd) {
      this.cards.forEach(function (c) { c.video.currentTime = 0; });
      this.startDriftS = null;
    }
    this.playing = true;
    this.button.textContent = t("pause_together", "Pause");
    // Every play() in the same task, so the browser starts the videos in one frame.
    var started = this.cards.map(function (c) {
      var p = c.video.play();
      return p && p.catch ? p.catch(function () { /* reported by events */ }) : p;
    });
    Promise.all(started).then(function () {
      window.requestAnimationFrame(function () { self.sample(); });
    });
  };

  SyncClock.prototype.pause = function () {
    clearTimeout(this.restartTimer);
    this.playing = false;
    this.cards.forEach(function (c) {
      if (!c.video.paused) { c.pauseCause = "paused_together"; c.video.pause(); }
    });
    this.button.textContent = t("play_together", "Play together");
    this.report("pause");
  };

  SyncClock.prototype.onEnded = function () {
    if (!this.playing) return;
    var self = this;
    var allEnded = this.cards.every(function (c) { return c.video.ended; });
    var restart = function () {
      self.report("loop");
      self.loop += 1;
      self.cards.forEach(function (c) {
        if (!c.video.paused) { c.pauseCause = "loop"; c.video.pause(); }
      });
      self.start(true);
    };
    clearTimeout(this.restartTimer);
    // Equal durations end within a frame of each other; a straggler is not waited for long.
    if (allEnded) restart(); else this.restartTimer = window.setTimeout(restart, RESTART_WAIT_MS);
  };

  VideoCard.prototype.setStatus = function (text, percent) {
    this.loadText.textContent = text;
    if (percent !== null && percent !== undefined) this.progress.value = percent;
  };

  VideoCard.prototype.fetchWhole = function () {
    var self = this;
    var started = performance.now();
    return fetch(this.src, { credentials: "same-origin" }).then(function (response) {
      if (!response.ok) throw new Error("HTTP " + response.status);
      var total = parseInt(response.headers.get("Content-Length") || "0", 10);
      var type = response.headers.get("Content-Type") || "video/mp4";
      if (!response.body || !response.body.getReader) {
        return response.blob().then(function (blob) { return { blob: blob, total: total }; });
      }
      var reader = response.body.getReader();
      var chunks = [];
      var received = 0;
      function pump() {
        return reader.read().then(function (step) {
          if (step.done) return { blob: new Blob(chunks, { type: type }), total: total };
          chunks.push(step.value);
          received += step.value.length;
          if (total > 0) {
            var pct = Math.min(100, Math.floor((100 * received) / total));
            self.setStatus(t("loading", "Loading") + " " + pct + "%", pct);
          }
          return pump();
        });
      }
      return pump();
    }).then(function (result) {
      if (result.total > 0 && result.blob.size !== result.total) {
        throw new Error("incomplete: " + result.blob.size + " of " + result.total + " bytes");
      }
      return { blob: result.blob, ms: performance.now() - started };
    });
  };

  VideoCard.prototype.load = function () {
    var self = this;
    var attempt = 0;
    this.setStatus(t("loading", "Loading") + " 0%", 0);
    function tryOnce() {
      attempt += 1;
      return self.fetchWhole().then(function (result) {
        return self.attach(result.blob).then(function () {
          self.page.queue.push("video_loaded", self.position, null, {
            bytes: result.blob.size,
            fetch_ms: Math.round(result.ms),
            attempts: attempt
          });
        });
      }, function (error) {
        if (attempt < LOAD_TRIES) {
          self.setStatus(t("retrying", "Retrying…"), 0);
          return new Promise(function (resolve) {
            window.setTimeout(resolve, 500 * Math.pow(2, attempt));
          }).then(tryOnce);
        }
        self.setStatus(t("load_failed", "Could not load this video. Please reload the page."), 0);
        self.card.classList.add("failed");
        self.page.queue.push("video_load_failed", self.position, null, {
          error: String(error && error.message ? error.message : error).slice(0, 200),
          attempts: attempt
        });
        return null;
      });
    }
    return tryOnce();
  };

  VideoCard.prototype.attach = function (blob) {
    var self = this;
    var v = this.video;
    return new Promise(function (resolve) {
      function onReady() {
        v.removeEventListener("loadeddata", onReady);
        self.ready = true;
        // Videos on one clock have no controls of their own: one button drives them all.
        v.controls = !self.page.clock;
        self.playButton.disabled = false;
        if (self.page.clock) self.page.clock.enableWhenReady();
        self.card.classList.add("ready");
        self.setStatus(t("ready", "Ready"), 100);
        resolve();
      }
      v.addEventListener("loadeddata", onReady);
      v.preload = "auto";
      v.src = URL.createObjectURL(blob);
      v.load();
    });
  };


  /* ---------------------------------------------------------------------------------------- */
  /* The method of adjustment: one video whose level the participant moves                     */

  // The time in the target level at the same gait cycle and fraction as `t` in the source
  // (app/participation/switching.py's rule); without whole-cycle times, the time itself.
  function mappedTime(t, source, target) {
    var n = Math.min(source.length, target.length);
    if (n === 0) return t;
    if (t < source[0]) return target[0] - (source[0] - t);
    for (var c = 0; c < n - 1; c++) {
      if (source[c] <= t && t < source[c + 1]) {
        var f = (t - source[c]) / (source[c + 1] - source[c]);
        return target[c] + f * (target[c + 1] - target[c]);
      }
    }
    return target[n - 1] + (t - source[n - 1]);
  }

  function Adjuster(page, root) {
    this.page = page;
    this.root = root;
    var node = document.getElementById("adjust-data");
    this.levels = node ? JSON.parse(node.textContent) : [];
    this.n = this.levels.length;
    this.fps = parseFloat(root.getAttribute("data-fps")) || 30;
    this.start = parseInt(root.getAttribute("data-start") || "0", 10);
    this.confirmAfterMs = 1000 * (parseFloat(root.getAttribute("data-confirm-after-s")) || 0);
    this.videos = [document.getElementById("adjust-a"), document.getElementById("adjust-b")];
    this.shown = 0;          // which of the two video elements is visible
    this.displayed = null;   // the level the visible element shows
    this.urls = {};          // level -> blob URL, as they load
    this.loaded = 0;
    var saved = page.state.position;
    this.current = saved === null || saved === undefined ? this.start : saved;
    this.switchToken = 0;
    this.slider = document.getElementById("adjust-slider");
    this.playButton = document.getElementById("adjust-play");
    this.up = document.getElementById("adjust-up");
    this.down = document.getElementById("adjust-down");
    this.loadNote = document.getElementById("adjust-load");
    this.movesKey = page.stateKey + ":moves";
    this.moves = load(this.movesKey, []);
    this.sendingMoves = false;
    this.movesIdle = [];
    this.openedAt = performance.now();
  }

  Adjuster.prototype.cycles = function (level) {
    var entry = this.levels[level];
    return entry && entry.cycle_times_s ? entry.cycle_times_s : [];
  };

  Adjuster.prototype.start_ = function () {
    var self = this;
    this.slider.value = String(this.current);
    this.slider.addEventListener("input", function () {
      self.show(parseInt(self.slider.value, 10));
    });
    this.slider.addEventListener("change", function () {
      self.setLevel(parseInt(self.slider.value, 10));
    });
    this.up.addEventListener("click", function () { self.setLevel(self.current + 1); });
    this.down.addEventListener("click", function () { self.setLevel(self.current - 1); });
    this.playButton.addEventListener("click", function () { self.togglePlay(); });
    this.videos.forEach(function (v) {
      v.addEventListener("play", function () {
        if (v === self.videos[self.shown]) {
          self.page.queue.push("play", self.displayed, v.currentTime, {});
          self.playButton.textContent = t("pause", "Pause");
        }
      });
      v.addEventListener("pause", function () {
        if (v === self.videos[self.shown]) {
          self.page.queue.push("pause", self.displayed, v.currentTime, {});
          self.playButton.textContent = t("play", "Play");
        }
      });
    });
    this.sendMoves();
    // The levels nearest the start first, so the first moves are ready soonest.
    var order = this.levels.map(function (_e, k) { return k; });
    var from = this.current;
    order.sort(function (a, b) { return Math.abs(a - from) - Math.abs(b - from) || a - b; });
    var chain = Promise.resolve();
    order.forEach(function (level) {
      chain = chain.then(function () { return self.fetchLevel(level); });
    });
    var wait = Math.max(0, this.confirmAfterMs - (performance.now() - this.openedAt));
    window.setTimeout(function () { self.confirmable = true; self.updateConfirm(); }, wait);
  };

  Adjuster.prototype.updateConfirm = function () {
    var ready = this.confirmable && this.displayed !== null;
    this.page.confirm.disabled = !ready || this.page.submitting;
    this.page.note.textContent = ready
      ? t("adjust_ready", "Confirm when the runner looks the most natural.")
      : t("adjust_wait", "Watch and adjust; you can confirm in a moment.");
  };

  Adjuster.prototype.fetchLevel = function (level) {
    var self = this;
    var entry = this.levels[level];
    var attempt = 0;
    var started = performance.now();
    function once() {
      attempt += 1;
      return fetch(entry.url, { credentials: "same-origin" }).then(function (response) {
        if (!response.ok) throw new Error("HTTP " + response.status);
        return response.blob();
      }).then(function (blob) {
        self.urls[level] = URL.createObjectURL(blob);
        self.loaded += 1;
        self.page.queue.push("video_loaded", level, null, {
          bytes: blob.size, fetch_ms: Math.round(performance.now() - started), attempts: attempt });
        self.loadNote.textContent = self.loaded < self.n
          ? t("adjust_loaded", "Settings loaded:") + " " + self.loaded + " / " + self.n + ". " +
            t("adjust_order", "The settings nearest the start load first; the others follow while you watch.")
          : t("adjust_all_loaded", "All settings are loaded.");
        if (self.displayed === null && level === self.current) self.first(level);
        else if (self.wanted === level) self.show(level);
      }, function (error) {
        if (attempt < LOAD_TRIES) {
          return new Promise(function (resolve) {
            window.setTimeout(resolve, 500 * Math.pow(2, attempt));
          }).then(once);
        }
        self.page.queue.push("video_load_failed", level, null, {
          error: String(error && error.message ? error.message : error).slice(0, 200),
          attempts: attempt });
        self.loadNote.textContent = t("load_failed", "Could not load this video. Please reload the page.");
        return null;
      });
    }
    return once();
  };

  // The first level is ready: show it and enable the controls.
  Adjuster.prototype.first = function (level) {
    var self = this;
    var v = this.videos[this.shown];
    v.addEventListener("loadeddata", function onReady() {
      v.removeEventListener("loadeddata", onReady);
      self.displayed = level;
      [self.slider, self.playButton, self.up, self.down].forEach(function (el) { el.disabled = false; });
      self.updateConfirm();
    });
    v.preload = "auto";
    v.dataset.level = String(level);
    v.src = this.urls[level];
    v.load();
  };

  Adjuster.prototype.togglePlay = function () {
    var v = this.videos[this.shown];
    if (v.paused) v.play().catch(function () { /* a refused play leaves it paused */ });
    else v.pause();
  };

  // A move the participant made (a key, a button, the slider released): shown and stored.
  Adjuster.prototype.setLevel = function (level) {
    if (this.displayed === null) return;
    level = Math.max(0, Math.min(this.n - 1, level));
    this.slider.value = String(level);
    this.show(level);
    if (level === this.current) return;
    this.current = level;
    this.page.state.position = level;
    save(this.page.stateKey, this.page.state);
    this.moves.push({ id: newId(), kind: "move", positions: [level],
                      trial_index: this.page.trialIndex, client_ts_ms: Date.now() });
    save(this.movesKey, this.moves);
    this.sendMoves();
  };

  // Show `level` at the same gait phase as the frame on screen (a loaded level at once, a
  // level still loading as soon as it arrives).
  Adjuster.prototype.show = function (level) {
    if (this.displayed === null) return;
    this.wanted = level;
    if (level === this.displayed) return;
    if (!this.urls[level]) {
      this.loadNote.textContent = t("adjust_loading", "Loading this setting…");
      return;
    }
    var self = this;
    var token = ++this.switchToken;
    var from = this.videos[this.shown];
    var to = this.videos[1 - this.shown];
    var fromLevel = this.displayed;
    var playing = !from.paused;
    function seek() {
      if (token !== self.switchToken) return;
      var t0 = from.currentTime;
      var duration = isFinite(to.duration) && to.duration > 0 ? to.duration : from.duration;
      var t1 = mappedTime(t0, self.cycles(fromLevel), self.cycles(level));
      // Into the loop, and onto the middle of a frame so the decoder shows that frame.
      t1 = ((t1 % duration) + duration) % duration;
      t1 = (Math.floor(t1 * self.fps) + 0.5) / self.fps;
      to.addEventListener("seeked", function onSeeked() {
        to.removeEventListener("seeked", onSeeked);
        if (token !== self.switchToken) return;
        function swap() {
          if (token !== self.switchToken) return;
          to.hidden = false;
          from.hidden = true;
          if (!from.paused) from.pause();
          self.shown = 1 - self.shown;
          self.displayed = level;
          self.root.setAttribute("data-displayed", String(level));
          self.page.queue.push("switch", level, t1, { from: fromLevel, from_time_s: t0 });
        }
        if (playing) to.play().then(swap, swap); else swap();
      });
      to.currentTime = Math.min(t1, duration - 0.5 / self.fps);
    }
    if (to.dataset.level !== String(level)) {
      to.addEventListener("loadeddata", function onLoaded() {
        to.removeEventListener("loadeddata", onLoaded);
        seek();
      });
      to.preload = "auto";
      to.dataset.level = String(level);
      to.src = this.urls[level];
      to.load();
    } else {
      seek();
    }
  };

  // Moves are sent one at a time, in order, each retried with its own id until stored.
  Adjuster.prototype.sendMoves = function (retryMs) {
    var self = this;
    if (this.sendingMoves) return;
    if (this.moves.length === 0) {
      var waiters = this.movesIdle;
      this.movesIdle = [];
      waiters.forEach(function (resolve) { resolve(); });
      return;
    }
    this.sendingMoves = true;
    var move = this.moves[0];
    fetch(this.page.api + "/responses", {
      method: "POST",
      headers: { "Content-Type": "application/json", "Accept": "application/json" },
      body: JSON.stringify(move),
      credentials: "same-origin"
    }).then(function (response) {
      self.sendingMoves = false;
      if (response.ok || (response.status >= 400 && response.status < 500 && response.status !== 429)) {
        // Stored, or refused for good (the trial already answered): either way not resent.
        self.moves.shift();
        save(self.movesKey, self.moves);
        self.sendMoves(1000);
        return;
      }
      throw new Error("HTTP " + response.status);
    }).catch(function () {
      self.sendingMoves = false;
      var wait = retryMs || 1000;
      window.setTimeout(function () { self.sendMoves(Math.min(wait * 2, RETRY_MAX_MS)); }, wait);
    });
  };

  Adjuster.prototype.movesSent = function () {
    var self = this;
    if (this.moves.length === 0 && !this.sendingMoves) return Promise.resolve();
    return new Promise(function (resolve) { self.movesIdle.push(resolve); });
  };

  Adjuster.prototype.onKey = function (event) {
    if (event.target === this.slider) return false;  // the slider moves itself
    if (event.key === "ArrowLeft" || event.key === "ArrowDown") {
      this.setLevel(this.current - 1);
      return true;
    }
    if (event.key === "ArrowRight" || event.key === "ArrowUp") {
      this.setLevel(this.current + 1);
      return true;
    }
    if (event.key === " " && this.displayed !== null) {
      this.togglePlay();
      return true;
    }
    return false;
  };

  Adjuster.prototype.pauseAll = function () {
    this.videos.forEach(function (v) { if (!v.paused) v.pause(); });
  };

  /* ---------------------------------------------------------------------------------------- */
  /* The choice page                                                                            */

  function ChoicePage(root) {
    this.root = root;
    this.api = root.getAttribute("data-api");
    this.token = root.getAttribute("data-token");
    this.doneUrl = root.getAttribute("data-done-url");
    this.trialIndex = parseInt(root.getAttribute("data-trial-index") || "0", 10);
    this.trialCount = parseInt(root.getAttribute("data-trial-count") || "1", 10);
    this.study = this.trialCount > 1;
    this.upcoming = (root.getAttribute("data-upcoming") || "").split(" ").filter(Boolean);
    this.task = root.getAttribute("data-task") || "pick_one";
    this.answer = root.getAttribute("data-answer") || "choice";
    this.stateKey = "stridelab:" + this.token +
      (this.study ? ":trial:" + this.trialIndex : "") + ":state";
    this.state = load(this.stateKey, { position: null, comment: "", choice_id: null,
                                       choice_position: null, marks: {} });
    if (!this.state.marks) this.state.marks = {};
    this.queue = new EventQueue(this.api, this.token, this.study ? this.trialIndex : null);
    this.form = document.getElementById("choice-form");
    this.comment = document.getElementById("comment");
    this.confirm = document.getElementById("confirm");
    this.error = document.getElementById("choice-error");
    this.note = document.getElementById("selected-note");
    this.submitting = false;
    var self = this;
    this.clock = null;
    this.cards = Array.prototype.map.call(
      root.querySelectorAll(".video-card"), function (card) { return new VideoCard(card, self); }
    );
    this.adjuster = null;
    var adjustRoot = document.getElementById("adjust");
    if (this.task === "adjust" && adjustRoot) this.adjuster = new Adjuster(this, adjustRoot);
    var together = document.getElementById("play-together");
    if (root.getAttribute("data-together") === "true" && together) {
      this.clock = new SyncClock(this, together);
    }
  }

  ChoicePage.prototype.start = function () {
    var self = this;
    this.queue.push("page_load", null, null, (function () {
      var d = clientInfo();
      delete d.user_agent;
      d.resumed = self.state.position !== null || self.state.comment !== "";
      d.n_videos = self.cards.length;
      return d;
    })());
    this.restore();
    document.addEventListener("visibilitychange", function () {
      // Whether a video was playing as the page was hidden: the analysis may exclude
      // participants who looked away from a running video, not those who switched tabs between.
      var playing = self.playingCard();
      var details = { state: document.visibilityState, playing: playing !== null };
      if (playing !== null) details.playing_position = playing.position;
      self.queue.push("visibilitychange", playing ? playing.position : null,
                      playing ? playing.video.currentTime : null, details);
      if (document.visibilityState === "hidden") self.queue.beacon();
      else self.queue.schedule(0);
    });
    window.addEventListener("pagehide", function () { self.queue.beacon(); });
    if (this.comment) {
      this.comment.addEventListener("input", function () {
        self.state.comment = self.comment.value;
        save(self.stateKey, self.state);
      });
    }
    document.addEventListener("keydown", function (event) { self.onKey(event); });
    this.form.addEventListener("submit", function (event) {
      event.preventDefault();
      self.submit();
    });
    this.queue.flush();
    for (var k = 0; this.study && k < this.trialIndex; k++) {
      new EventQueue(this.api, this.token, k).flush();  // anything an earlier trial left
    }
    // One file at a time, in the order shown: the first videos become playable soonest; then
    // the next trial's videos, so they are in the browser's cache when it starts.
    if (this.adjuster) this.adjuster.start_();
    var chain = Promise.resolve();
    this.cards.forEach(function (card) {
      chain = chain.then(function () { return card.load(); });
    });
    this.upcoming.forEach(function (url) {
      chain = chain.then(function () {
        return fetch(url, { credentials: "same-origin" }).then(function (response) {
          return response.ok ? response.blob() : null;
        }, function () { return null; });
      });
    });
  };

  ChoicePage.prototype.restore = function () {
    if (this.comment) this.comment.value = this.state.comment || "";
    var marks = this.state.marks || {};
    this.cards.forEach(function (card) {
      var mark = marks[card.position];
      if (mark === undefined || mark === null) return;
      if (card.rankSelect) card.rankSelect.value = String(mark);
      card.ratingInputs.forEach(function (input) {
        input.checked = parseInt(input.value, 10) === mark;
      });
    });
    if (this.answer === "rank" || this.answer === "rating") this.showMarks();
    var position = this.state.position;
    if (position === null || position === undefined) return;
    for (var i = 0; i < this.cards.length; i++) {
      if (this.cards[i].position === position) {
        this.cards[i].radio.checked = true;
        this.showSelection(this.cards[i]);
      }
    }
  };

  ChoicePage.prototype.playingCard = function () {
    for (var i = 0; i < this.cards.length; i++) {
      var v = this.cards[i].video;
      if (!v.paused && !v.ended) return this.cards[i];
    }
    return null;
  };

  ChoicePage.prototype.pauseOthers = function (playing) {
    if (this.clock) return;  // videos on one clock play together
    this.cards.forEach(function (card) {
      if (card !== playing && !card.video.paused) {
        card.pauseCause = "another_video_played";
        card.video.pause();
      }
    });
  };

  ChoicePage.prototype.showSelection = function (card) {
    this.cards.forEach(function (c) { c.card.classList.toggle("selected", c === card); });
    this.note.textContent = t("selected", "Selected: video") + " " + card.label + ".";
    this.confirm.disabled = false;
  };

  ChoicePage.prototype.selected = function (card) {
    this.state.position = card.position;
    save(this.stateKey, this.state);
    this.queue.push("select", card.position, null, {});
    this.showSelection(card);
  };

  // Number keys pick the video with that label (pick tasks); space plays videos on one clock.
  ChoicePage.prototype.onKey = function (event) {
    var target = event.target;
    if (target && /^(TEXTAREA|SELECT|INPUT)$/.test(target.tagName) && target.type !== "radio") return;
    if (event.altKey || event.ctrlKey || event.metaKey) return;
    if (this.adjuster) {
      if (this.adjuster.onKey(event)) event.preventDefault();
      return;
    }
    if (event.key === " " && this.clock && !this.clock.button.disabled) {
      event.preventDefault();
      this.clock.button.click();
      return;
    }
    if (this.answer !== "choice" && this.answer !== "pick") return;
    for (var i = 0; i < this.cards.length; i++) {
      if (this.cards[i].label === event.key && this.cards[i].radio) {
        this.cards[i].radio.checked = true;
        this.selected(this.cards[i]);
        return;
      }
    }
  };

  // A rank or a rating of one video changed.
  ChoicePage.prototype.answered = function (card, kind, value) {
    if (value === null) delete this.state.marks[card.position];
    else this.state.marks[card.position] = value;
    save(this.stateKey, this.state);
    var details = {};
    details[kind] = value;
    this.queue.push("select", card.position, null, details);
    this.showMarks();
  };

  // Whether every video has its rank (all different) or its rating.
  ChoicePage.prototype.marksComplete = function () {
    var marks = this.state.marks;
    var values = this.cards.map(function (c) { return marks[c.position]; });
    if (values.some(function (v) { return v === undefined || v === null; })) return false;
    if (this.answer !== "rank") return true;
    return values.slice().sort().every(function (v, i, all) { return i === 0 || v !== all[i - 1]; });
  };

  ChoicePage.prototype.showMarks = function () {
    var complete = this.marksComplete();
    this.confirm.disabled = !complete;
    if (!complete) {
      this.note.textContent = this.answer === "rank" ? t("rank_first", "Give each video a different rank first.")
                                                      : t("rate_first", "Rate every video first.");
      return;
    }
    if (this.answer === "rating") {
      this.note.textContent = t("rated", "Rated: all videos.");
      return;
    }
    var marks = this.state.marks;
    var ordered = this.cards.slice().sort(function (a, b) { return marks[a.position] - marks[b.position]; });
    this.note.textContent = t("ranked", "Ranked: videos") + " " +
      ordered.map(function (c) { return c.label; }).join(", ") + ".";
  };

  ChoicePage.prototype.showError = function (text) {
    this.error.textContent = text;
    this.error.hidden = !text;
  };

  ChoicePage.prototype.submitAnswer = function () {
    if (this.submitting) return;
    var marks = this.state.marks;
    var body = { kind: this.answer, trial_index: this.trialIndex, client_ts_ms: Date.now() };
    var signature;
    if (this.answer === "adjust") {
      body.positions = [this.adjuster.current];
    } else if (this.answer === "pick") {
      if (this.state.position === null || this.state.position === undefined) {
        this.showError(this.task === "detect" ? t("pick_first_detect", "Select the video that has noise added first.")
                       : this.task === "ab" ? t("pick_first_ab", "Select the video that looks more natural first.")
                       : t("select_first", "Select the video that looks the most natural first."));
        return;
      }
      body.positions = [this.state.position];
    } else {
      if (!this.marksComplete()) { this.showMarks(); return; }
      var ordered = this.cards.slice();
      if (this.answer === "rank") {
        ordered.sort(function (a, b) { return marks[a.position] - marks[b.position]; });
      }
      body.positions = ordered.map(function (c) { return c.position; });
      if (this.answer === "rating") body.values = ordered.map(function (c) { return marks[c.position]; });
    }
    // A retry (even after a reload) of the same answer reuses its id, so it is stored once.
    signature = JSON.stringify([body.positions, body.values || null]);
    if (this.state.choice_id === null || this.state.choice_position !== signature) {
      this.state.choice_id = newId();
      this.state.choice_position = signature;
      save(this.stateKey, this.state);
    }
    body.id = this.state.choice_id;
    this.submitting = true;
    this.confirm.disabled = true;
    this.showError("");
    this.note.textContent = t("saving_answer", "Saving your answer…");
    var self = this;
    // An adjustment's moves are stored before its final level.
    (this.adjuster ? this.adjuster.movesSent() : Promise.resolve()).then(function () {
      self.send(body, 1000);
    });
  };

  ChoicePage.prototype.submit = function () {
    if (this.answer !== "choice") { this.submitAnswer(); return; }
    if (this.submitting) return;
    var position = this.state.position;
    if (position === null || position === undefined) {
      this.showError(t("select_first", "Select the video that looks the most natural first."));
      return;
    }
    // A retry (even after a reload) of the same choice reuses its id, so it is stored once.
    if (this.state.choice_id === null || this.state.choice_position !== position) {
      this.state.choice_id = newId();
      this.state.choice_position = position;
      save(this.stateKey, this.state);
    }
    this.submitting = true;
    this.confirm.disabled = true;
    this.showError("");
    this.note.textContent = t("saving", "Saving your choice…");
    var body = {
      id: this.state.choice_id,
      position: position,
      comment: this.comment ? this.comment.value : "",
      client_ts_ms: Date.now()
    };
    if (this.study) body.trial_index = this.trialIndex;
    this.send(body, 1000);
  };

  ChoicePage.prototype.send = function (body, retryMs) {
    var self = this;
    var answer = this.answer !== "choice";
    fetch(this.api + (answer ? "/responses" : "/choice"), {
      method: "POST",
      headers: { "Content-Type": "application/json", "Accept": "application/json" },
      body: JSON.stringify(body),
      credentials: "same-origin"
    }).then(function (response) {
      if (response.ok || response.status === 409) {
        // Stored now, or a choice was stored before (the first stands): either way the server
        // holds this trial's choice, and only now may the page move on.
        if (answer) {
          self.note.textContent = response.ok
            ? t("stored_answer", "Your answer is stored.")
            : t("stored_answer_before", "An answer was already stored for you; the first one stands.");
        } else {
          self.note.textContent = response.ok
            ? t("stored", "Your choice is stored.")
            : t("stored_before", "A choice was already stored for you; the first one stands.");
        }
        if (!response.ok) {
          self.finish(self.study ? "/p/" + self.token : self.doneUrl);
          return;
        }
        return response.json().catch(function () { return {}; }).then(function (data) {
          self.finish(data && data.next_url ? data.next_url : self.doneUrl);
        });
      }
      if (response.status >= 400 && response.status < 500 && response.status !== 429) {
        return response.json().catch(function () { return {}; }).then(function (data) {
          self.submitting = false;
          self.confirm.disabled = false;
          self.note.textContent = "";
          self.showError((answer ? t("answer_not_saved", "Your answer could not be saved:")
                                 : t("not_saved", "Your choice could not be saved:")) + " " +
                         (data && data.detail ? data.detail : t("error", "error") + " " + response.status));
        });
      }
      self.retrySend(body, retryMs);
    }, function () {
      self.retrySend(body, retryMs);
    });
  };

  ChoicePage.prototype.retrySend = function (body, retryMs) {
    var self = this;
    this.note.textContent = t("offline", "Could not reach the server; trying again…");
    window.setTimeout(function () {
      self.send(body, Math.min(retryMs * 2, RETRY_MAX_MS));
    }, retryMs);
  };

  ChoicePage.prototype.finish = function (nextUrl) {
    var self = this;
    if (this.clock && this.clock.playing) this.clock.pause();
    if (this.adjuster) this.adjuster.pauseAll();
    this.cards.forEach(function (card) {
      if (!card.video.paused) card.video.pause();
    });
    this.queue.drain(3000).then(function (drained) {
      if (!drained) self.queue.beacon();
      window.location.assign(nextUrl || self.doneUrl);
    });
  };

  /* ---------------------------------------------------------------------------------------- */
  /* The done page: it exists only once the server has stored the choice                        */

  function donePage(root) {
    var url = root.getAttribute("data-redirect-url");
    var token = root.getAttribute("data-token");
    var api = root.getAttribute("data-api");
    // Events the choice page could not hand over (a network cut just before leaving) are still
    // in localStorage: send them from here, then forget this participant's page state.
    var queues = [];
    if (token && api) {
      queues.push(new EventQueue(api, token));
      var prefix = "stridelab:" + token + ":events:";
      try {
        for (var i = 0; i < window.localStorage.length; i++) {
          var key = window.localStorage.key(i);
          if (key && key.indexOf(prefix) === 0) {
            queues.push(new EventQueue(api, token, parseInt(key.slice(prefix.length), 10)));
          }
        }
      } catch (e) {
        /* no storage */
      }
    }
    var drained = Promise.all(queues.map(function (q) { return q.drain(3000); })).then(
      function (all) { return all.every(Boolean); });
    var shown = new Promise(function (resolve) { window.setTimeout(resolve, 2500); });
    drained.then(function (allSent) {
      if (allSent && token) {
        try {
          var stale = [];
          for (var j = 0; j < window.localStorage.length; j++) {
            var k = window.localStorage.key(j);
            if (k && k.indexOf("stridelab:" + token + ":") === 0 && /:state$/.test(k)) stale.push(k);
          }
          stale.forEach(function (k) { window.localStorage.removeItem(k); });
        } catch (e) {
          /* nothing stored */
        }
      }
    });
    if (!url) return;
    // The participant sees the code for a moment; the server stored the choice before this
    // page existed, so leaving for the panel now is safe.
    Promise.all([drained, shown]).then(function () { window.location.assign(url); });
  }

  /* ---------------------------------------------------------------------------------------- */
  /* The device gate on the consent page (app/participation/gate.py checks the same again)      */

  function deviceGate(form) {
    var minW = parseInt(form.getAttribute("data-gate-min-w"), 10);
    var minH = parseInt(form.getAttribute("data-gate-min-h"), 10);
    var box = document.getElementById("gate-refusal");
    var reason = document.getElementById("gate-reason");
    function touchOnly() {
      return !!(window.matchMedia && window.matchMedia("(pointer: coarse)").matches &&
                !window.matchMedia("(any-pointer: fine)").matches);
    }
    function check() {
      var w = window.innerWidth, h = window.innerHeight, touch = touchOnly();
      document.getElementById("gate-window-w").value = String(w);
      document.getElementById("gate-window-h").value = String(h);
      document.getElementById("gate-touch-only").value = touch ? "1" : "0";
      var text = null;
      if (touch) text = box.getAttribute("data-phone");
      else if (w < minW || h < minH) {
        text = box.getAttribute("data-small").replace("%(w)s", minW).replace("%(h)s", minH)
          .replace("%(got_w)s", w).replace("%(got_h)s", h);
      }
      box.hidden = text === null;
      form.hidden = text !== null;
      reason.textContent = text || "";
    }
    check();
    window.addEventListener("resize", check);
  }

  var gated = document.getElementById("consent-form");
  if (gated && gated.hasAttribute("data-gate-min-w")) deviceGate(gated);
  var root = document.getElementById("participation");
  if (root) { measureRefresh(); new ChoicePage(root).start(); }
  var done = document.getElementById("done");
  if (done) donePage(done);
})();
