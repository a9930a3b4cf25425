// The clip page of the DNIA listening study: unlock the options when the clip has played to
// its end, cast a vote on a click or a key (1-5) at once, go back with backspace, time out.
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("clip-data").textContent);
  var player = document.getElementById("player");
  var buttons = Array.prototype.slice.call(document.querySelectorAll("button.option"));
  var status = document.getElementById("status");
  var hint = document.getElementById("hint");
  var timer = document.getElementById("timer");
  var started = performance.now();
  var sending = false;
  var finished = false;

  function listened() {
    // Seconds of audio played: the sum of the player's played ranges.
    var total = 0;
    for (var i = 0; i < player.played.length; i++) {
      total += player.played.end(i) - player.played.start(i);
    }
    return Math.round(total * 1000) / 1000;
  }

  function unlock() {
    buttons.forEach(function (b) { b.disabled = false; });
    hint.textContent = "Choose the next step (keys 1-5).";
  }

  function post(url, body) {
    return fetch(url, {
      method: "POST",
      credentials: "same-origin",
      headers: { "Content-Type": "application/json", "X-DNIA-Form": data.form_token },
      body: JSON.stringify(body),
    }).then(function (response) {
      return response.json().catch(function () { return {}; }).then(function (json) {
        if (!response.ok) { throw new Error(json.error || ("the server answered " + response.status)); }
        return json;
      });
    });
  }

  function leave(url) {
    finished = true;
    window.location.assign(url);
  }

  function vote(button) {
    if (sending || finished || button.disabled) { return; }
    sending = true;
    buttons.forEach(function (b) { b.disabled = true; });
    status.textContent = "";
    post(data.vote_url, {
      clip_id: data.clip_id,
      choice: button.getAttribute("data-choice"),
      listened_s: listened(),
      seconds_to_vote: Math.round((performance.now() - started)) / 1000,
    }).then(function (json) {
      leave(json.next);
    }).catch(function (error) {
      sending = false;
      status.textContent = "Your answer was not saved (" + error.message + "); please choose again.";
      unlock();
    });
  }

  buttons.forEach(function (b) { b.addEventListener("click", function () { vote(b); }); });
  player.addEventListener("ended", unlock);

  document.addEventListener("keydown", function (event) {
    if (event.ctrlKey || event.metaKey || event.altKey) { return; }
    if (event.key === " " || event.code === "Space") {
      event.preventDefault();
      if (player.paused) { player.play(); } else { player.pause(); }
    } else if (event.key >= "1" && event.key <= "5") {
      var b = buttons[Number(event.key) - 1];
      if (b) { event.preventDefault(); vote(b); }
    } else if (event.key === "Backspace" && data.back_url) {
      event.preventDefault();
      leave(data.back_url);
    }
  });

  if (data.time_limit_s && !data.heard) {
    var deadline = started + data.time_limit_s * 1000;
    var tick = setInterval(function () {
      var left = Math.max(0, Math.ceil((deadline - performance.now()) / 1000));
      timer.textContent = left + " s left";
      if (left > 0 || sending || finished) { return; }
      clearInterval(tick);
      sending = true;
      buttons.forEach(function (b) { b.disabled = true; });
      post(data.timeout_url, { clip_id: data.clip_id, listened_s: listened() })
        .then(function (json) { leave(json.next); })
        .catch(function (error) { status.textContent = "Time is up (" + error.message + ")."; });
    }, 250);
  }
})();
