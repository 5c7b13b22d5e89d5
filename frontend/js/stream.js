// WebSocket client of GET /api/v1/runs/{id}/stream: JSON messages and binary map frames,
// handled strictly in arrival order (binary frames are inflated asynchronously), with
// reconnection after a drop (not after 4401 wrong token or 4404 unknown run).

import { streamUrl, reportUnauthorized, request } from './api.js';
import { unpack } from './link.js';

export class RunStream {
  /**
   * handlers: onJson(msg), onBinary(header, payload), onState(state, detail)
   * with state in 'connecting' | 'open' | 'closed' | 'unauthorized' | 'gone'.
   */
  constructor(runId, handlers) {
    this.runId = runId;
    this.h = handlers;
    this.ws = null;
    this.closedByUs = false;
    this.retry = 0;
    this.timer = null;
    this.chain = Promise.resolve();
    this.generation = 0;
    this.stats = { json: 0, binary: 0, bytes: 0, errors: 0 };
  }

  connect() {
    clearTimeout(this.timer);
    this.closedByUs = false;
    const gen = ++this.generation;
    let ws;
    try {
      ws = new WebSocket(streamUrl(this.runId));
    } catch (err) {
      this.h.onState?.('closed', String(err));
      this._schedule();
      return;
    }
    ws.binaryType = 'arraybuffer';
    this.ws = ws;
    this.h.onState?.('connecting');
    let opened = false;
    ws.onopen = () => { if (gen === this.generation) { opened = true; this.retry = 0; this.h.onState?.('open'); } };
    ws.onmessage = (ev) => {
      if (gen !== this.generation) return;
      const data = ev.data;
      this.chain = this.chain.then(() => (gen === this.generation ? this._handle(data) : null)).catch(err => {
        this.stats.errors++;
        console.error('stream message failed', err);
      });
    };
    ws.onclose = (ev) => {
      if (gen !== this.generation) return;
      this.ws = null;
      if (ev.code === 4401) {
        reportUnauthorized(`stream of run ${this.runId}`);
        this.h.onState?.('unauthorized', ev.reason);
      } else if (ev.code === 4404) {
        this.h.onState?.('gone', ev.reason);
      } else if (!opened && !this.closedByUs) {
        // The server refuses the handshake before accepting it, so the browser sees 1006, not
        // 4401/4404: ask the REST API what is wrong.
        this._diagnose(gen);
      } else {
        this.h.onState?.('closed', ev.reason || `code ${ev.code}`);
        if (!this.closedByUs) this._schedule();
      }
    };
  }

  /**
   * Why a handshake failed: an invalid control request is authorised (401) and resolved
   * (404) before its body is validated (422), and changes nothing.
   */
  async _diagnose(gen) {
    let status = 0;
    try {
      await request('POST', `/runs/${encodeURIComponent(this.runId)}/control`, { action: '' });
    } catch (err) {
      status = err.status;
    }
    if (gen !== this.generation) return;
    if (status === 401) {
      reportUnauthorized(`stream of run ${this.runId}`);
      this.h.onState?.('unauthorized', 'missing or wrong token');
    }
    else if (status === 404) this.h.onState?.('gone', `unknown run id '${this.runId}'`);
    else {
      this.h.onState?.('closed', status ? 'handshake refused' : 'server unreachable');
      this._schedule();
    }
  }

  async _handle(data) {
    if (typeof data === 'string') {
      this.stats.json++;
      this.stats.bytes += data.length;
      this.h.onJson?.(JSON.parse(data));
    } else {
      this.stats.binary++;
      this.stats.bytes += data.byteLength;
      const { header, payload } = await unpack(data);
      this.h.onBinary?.(header, payload);
    }
  }

  _schedule() {
    clearTimeout(this.timer);
    const delay = Math.min(10000, 500 * 2 ** this.retry++);
    this.timer = setTimeout(() => this.connect(), delay);
  }

  /** Drop the connection and open a fresh one (a new snapshot follows). */
  reconnect() {
    this.close();
    this.connect();
  }

  close() {
    this.closedByUs = true;
    clearTimeout(this.timer);
    this.generation++;
    if (this.ws) {
      try { this.ws.close(1000, 'console closed the stream'); } catch { /* already closed */ }
      this.ws = null;
    }
  }

  get open() { return !!this.ws && this.ws.readyState === WebSocket.OPEN; }
}
