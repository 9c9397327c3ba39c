// The /ws stream with automatic reconnection. The server sends the scene first on every
// connection, so a reconnect needs no extra request: the page just gets `scene` again.

/**
 * @typedef {Object} StreamHandlers
 * @property {(scene: import("./protocol.js").Scene) => void} [scene]
 * @property {(frame: import("./protocol.js").StateFrame) => void} [snapshot]
 * @property {(marker: import("./protocol.js").MarkerMsg) => void} [marker]
 * @property {(connected: boolean) => void} [connection]
 */

/**
 * Opens /ws and keeps it open: on close it retries with a capped exponential backoff (a console
 * restart or a laptop waking up should come back on its own, without hammering the server).
 * @param {StreamHandlers} handlers
 * @returns {{close: () => void, connected: () => boolean}}
 */
export function openStream(handlers) {
  let ws = null;
  let up = false;
  let stopped = false;
  let delayMs = 250;
  let retry = null;

  const setUp = (v) => {
    if (v !== up) {
      up = v;
      handlers.connection?.(v);
    }
  };

  const connect = () => {
    const scheme = location.protocol === "https:" ? "wss:" : "ws:";
    ws = new WebSocket(`${scheme}//${location.host}/ws`);
    ws.onopen = () => {
      delayMs = 250;
      setUp(true);
    };
    ws.onmessage = (ev) => {
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return; // not ours; never let one bad message kill the page
      }
      if (msg.type === "snapshot") handlers.snapshot?.(msg);
      else if (msg.type === "marker") handlers.marker?.(msg);
      else if (msg.type === "scene") handlers.scene?.(msg);
    };
    ws.onclose = () => {
      setUp(false);
      if (stopped) return;
      retry = setTimeout(connect, delayMs);
      delayMs = Math.min(delayMs * 2, 4000);
    };
    // onerror is always followed by onclose, which does the retry.
  };

  connect();
  handlers.connection?.(false);
  return {
    close() {
      stopped = true;
      clearTimeout(retry);
      ws?.close();
    },
    connected: () => up,
  };
}
