// REST client of the ground station (/api/v1): bearer token, JSON bodies, error details.

export const API = '/api/v1';
const TOKEN_KEY = 'landing.token';

/** An HTTP error with the server's `detail` (a string, or a list of "field: reason" strings). */
export class ApiError extends Error {
  constructor(status, detail, path) {
    const text = Array.isArray(detail) ? detail.join('; ') : (detail ?? `HTTP ${status}`);
    super(`${status}: ${typeof text === 'string' ? text : JSON.stringify(text)}`);
    this.status = status;
    this.detail = detail;
    this.path = path;
  }
  /** The problems as a list of strings (422 lists stay lists). */
  get problems() {
    if (Array.isArray(this.detail)) return this.detail.map(p => (typeof p === 'string' ? p : JSON.stringify(p)));
    return [typeof this.detail === 'string' ? this.detail : JSON.stringify(this.detail ?? this.message)];
  }
}

let unauthorizedHandler = () => {};

/** Called with the failing path on every 401 (REST) or 4401 (WebSocket). */
export function onUnauthorized(fn) { unauthorizedHandler = fn; }
export function reportUnauthorized(path) { unauthorizedHandler(path); }

/** The token: from `#token=...` in the URL (stored), else from localStorage. */
export function initToken(loc = window.location, storage = window.localStorage) {
  const hash = new URLSearchParams(loc.hash.replace(/^#/, ''));
  const fromHash = hash.get('token');
  if (fromHash) {
    storage.setItem(TOKEN_KEY, fromHash);
    hash.delete('token');
    const rest = hash.toString();
    try {
      history.replaceState(null, '', loc.pathname + loc.search + (rest ? `#${rest}` : ''));
    } catch { /* not fatal: the token stays visible in the address bar */ }
  }
  return getToken(storage);
}

export function getToken(storage = window.localStorage) {
  try { return storage.getItem(TOKEN_KEY) || ''; } catch { return ''; }
}

export function setToken(token, storage = window.localStorage) {
  if (token) storage.setItem(TOKEN_KEY, token); else storage.removeItem(TOKEN_KEY);
}

/** fetch with the bearer token; resolves to the parsed JSON (null for 204), throws ApiError. */
export async function request(method, path, body, { raw = false } = {}) {
  const headers = {};
  const token = getToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  const init = { method, headers, cache: 'no-store' };
  if (body !== undefined) {
    headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(body);
  }
  let res;
  try {
    res = await fetch(API + path, init);
  } catch (err) {
    throw new ApiError(0, `network error: ${err.message} (is the server running?)`, path);
  }
  if (res.status === 401) reportUnauthorized(path);
  if (!res.ok) {
    let detail = `HTTP ${res.status} ${res.statusText}`;
    try {
      const data = await res.json();
      detail = data.detail ?? detail;
    } catch { /* not JSON */ }
    throw new ApiError(res.status, detail, path);
  }
  if (raw) return res;
  if (res.status === 204) return null;
  const type = res.headers.get('content-type') || '';
  return type.includes('json') ? res.json() : res.text();
}

export const get = (path, opts) => request('GET', path, undefined, opts);
export const post = (path, body) => request('POST', path, body ?? {});
export const put = (path, body) => request('PUT', path, body);
export const del = (path) => request('DELETE', path);

/** Parse X-Map-Origin "x,y", X-Map-Resolution, X-Map-Shape "rows,cols" into a georeference. */
export function mapHeaders(headers) {
  const origin = (headers.get('X-Map-Origin') || '').split(',').map(Number);
  const shape = (headers.get('X-Map-Shape') || '').split(',').map(Number);
  const resolution = Number(headers.get('X-Map-Resolution'));
  if (origin.length !== 2 || shape.length !== 2 || ![...origin, ...shape, resolution].every(Number.isFinite)) {
    return null;
  }
  const range = (headers.get('X-Map-Range') || '').split(',').map(Number);
  return {
    origin, resolution, rows: shape[0], cols: shape[1],
    layer: headers.get('X-Map-Layer') || '',
    range: range.length === 2 && range.every(Number.isFinite) ? range : null,
    slopeMaxDeg: Number(headers.get('X-Slope-Max-Deg')) || null,
    t_ns: Number(headers.get('X-Map-T-Ns')) || null,
  };
}

/** A georeferenced PNG: {bitmap, geo} or throws ApiError (404 included). */
export async function fetchGeoPng(path) {
  const res = await request('GET', path, undefined, { raw: true });
  const geo = mapHeaders(res.headers);
  if (!geo) throw new ApiError(res.status, 'image without X-Map-Origin / X-Map-Resolution / X-Map-Shape headers', path);
  const blob = await res.blob();
  const bitmap = await createImageBitmap(blob);
  return { bitmap, geo };
}

/** The websocket URL of a run's stream. */
export function streamUrl(runId, loc = window.location) {
  const scheme = loc.protocol === 'https:' ? 'wss' : 'ws';
  return `${scheme}://${loc.host}${API}/runs/${encodeURIComponent(runId)}/stream?token=${encodeURIComponent(getToken())}`;
}
