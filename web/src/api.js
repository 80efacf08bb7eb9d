// Talks to tessera-serve's annotation API (W3C Web Annotation JSON-LD) for one tileset.
const TOKEN_KEY = 'tessera.token';

export class ApiError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

// The server names a tileset by its folder: /tilesets/{name}/tileset.json. Other URLs (a foreign
// tileset) have no annotations.
export function tilesetName(url) {
  const match = new URL(url, location.href).pathname.match(/^\/tilesets\/([^/]+)\/tileset\.json$/);
  return match ? decodeURIComponent(match[1]) : null;
}

export class AtlasClient {
  constructor(tileset, tilesetUrl) {
    this.tileset = tileset;
    this.tilesetUrl = tilesetUrl;
    this.token = sessionStorage.getItem(TOKEN_KEY) || '';
  }

  setToken(token) {
    this.token = token;
    if (token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
  }

  async request(method, path, { body, etag } = {}) {
    const headers = { Accept: 'application/json' };
    if (this.token) headers.Authorization = `Bearer ${this.token}`;
    if (body !== undefined) headers['Content-Type'] = 'application/ld+json';
    if (etag) headers['If-Match'] = etag;
    const response = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
    const text = await response.text();
    let json = null;
    try { json = text ? JSON.parse(text) : null; } catch { json = null; }
    if (!response.ok) {
      const reason = (json && (json.error || json.message)) || text || response.statusText;
      throw new ApiError(response.status, `${method} ${path}: ${response.status} ${reason}`);
    }
    return { json, etag: response.headers.get('ETag') };
  }

  collection(suffix) { return `/api/tilesets/${encodeURIComponent(this.tileset)}/${suffix}`; }

  // Checks the token with a read (for servers without GET /api/me: what it may write shows on the first write).
  async verifyToken() { await this.request('GET', '/api/vocabulary'); }

  // Who the token is and what it may do: { authenticated, user, role, can: { read, create, editOwn,
  // editAny, restore, admin } }; null from a server that has no GET /api/me.
  async me() {
    try {
      return (await this.request('GET', '/api/me')).json;
    } catch (error) {
      if (error.status === 404) return null;
      throw error;
    }
  }

  async vocabulary() { return (await this.request('GET', '/api/vocabulary')).json; }

  // All pages of the tileset's annotations that match `filters` (the server's query parameters).
  async list(filters = {}) {
    const query = new URLSearchParams(Object.entries(filters).filter(([, v]) => v !== '' && v != null));
    query.set('limit', '1000');
    const items = [];
    let url = `${this.collection('annotations')}?${query}`;
    for (let page = 0; url && page < 50; page++) {
      const { json } = await this.request('GET', url);
      items.push(...json.items);
      url = json.next ? new URL(json.next, location.href).pathname + new URL(json.next, location.href).search : null;
    }
    return items;
  }

  async create(annotation) { return this.request('POST', this.collection('annotations'), { body: annotation }); }

  async get(id) { return this.request('GET', annotationPath(id)); }

  async patch(id, etag, patch) { return this.request('PATCH', annotationPath(id), { body: patch, etag }); }

  async remove(id, etag) { return this.request('DELETE', annotationPath(id), { etag }); }

  // The server's distance between two points: straight, and along the full-resolution surface.
  async distance(a, b) {
    const xyz = (p) => [p.x, p.y, p.z].map((v) => v.toFixed(4)).join(',');
    return (await this.request('GET', `${this.collection('distance')}?from=${xyz(a)}&to=${xyz(b)}`)).json;
  }

  async compare(from, to) {
    return (await this.request('GET', `${this.collection('compare')}?${new URLSearchParams({ from, to })}`)).json;
  }

  async statistics(filters = {}) {
    const query = new URLSearchParams(Object.entries(filters).filter(([, v]) => v !== '' && v != null));
    return (await this.request('GET', `${this.collection('statistics')}?${query}`)).json;
  }
}

// Annotation ids come back as URLs (base + /api/annotations/{id}); the path is what we fetch.
export function annotationPath(id) {
  const path = new URL(id, location.href).pathname;
  return path.startsWith('/api/annotations/') ? path : `/api/annotations/${encodeURIComponent(id)}`;
}
