// The clip page of the DNIA listening study: unlock the options when the clip has played to
// its end; with data.confirm (the default, as on the paper's page) a click or a key (1-5)
// selects an option and the Confirm button or Enter casts the vote; without it a click or a
// key casts the vote at once.  Backspace goes back, the timer times the clip out.
(function () {
  "use strict";
  var data = JSON.parse(document.getElementById("clip-data").textContent);
  var player = document.getElementById("player");
  var buttons = Array.prototype.slice.call(document.querySelectorAll("button.option"));
  var status = document.getElementById("status");
  var hint = document.getElementById("hint");
  var timer = document.getElementById("timer");
  var confirmButton = data.confirm ? document.getElementById("confirm") : null;
  var selected = null;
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
    if (confirmButton) {
      confirmButton.disabled = selected === null;
      hint.textContent = "Select the next step (keys 1-5), then Confirm (Enter).";
    } else {
      hint.textContent = "Choose the next step (keys 1-5).";
    }
  }

  function lock() {
    buttons.forEach(function (b) { b.disabled = true; });
    if (confirmButton) { confirmButton.disabled = true; }
  }

  function select(button) {
    // Highlight one option (the only one); the vote waits for Confirm.
    if (sending || finished || button.disabled) { return; }
    selected = button;
    buttons.forEach(function (b) {
      b.classList.toggle("selected", b === button);
      b.setAttribute("aria-pressed", b === button ? "true" : "false");
    });
    confirmButton.disabled = false;
    status.textContent = "";
  }

  function choose(button) {
    if (confirmButton) { select(button); } else { vote(button); }
  }

  function confirmChoice() {
    if (confirmButton && selected !== null && !confirmButton.disabled) { vote(selected); }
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
    lock();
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

  buttons.forEach(function (b) { b.addEventListener("click", function () { choose(b); }); });
  if (confirmButton) { confirmButton.addEventListener("click", confirmChoice); }
  player.addEventListener("ended", unlock);

  document.addEventListener("keydown", function (event) {
    if (event.ctrlKey || event.metaKey || event.altKey) { return; }
    if (event.key === " " || event.code === "Space") {
      event.preventDefault();
      if (player.paused) { player.play(); } else { player.pause(); }
    } else if (event.key >= "1" && event.key <= "5") {
      var b = buttons[Number(event.key) - 1];
      if (b) { event.preventDefault(); choose(b); }
    } else if (event.key === "Enter" && confirmButton) {
      // Enter confirms whatever has focus (a focused option would otherwise be clicked).
      event.preventDefault();
      confirmChoice();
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
      lock();
      post(data.timeout_url, { clip_id: data.clip_id, listened_s: listened() })
        .then(function (json) { leave(json.next); })
        .catch(function (error) { status.textContent = "Time is up (" + error.message + ")."; });
    }, 250);
  }
})();
