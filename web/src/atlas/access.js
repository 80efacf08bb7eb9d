// Who the atlas's API token is and what it may do: sign in and out, GET /api/me, and the read-only
// fallback when a server without it refuses a write.
import { ApiError } from '../api.js';

export const accessHtml = () => `
      <section id="access">
        <div id="access-status"></div>
        <form id="sign-in"><input id="token" type="password" placeholder="API token" autocomplete="off">
          <button type="submit">Sign in</button></form>
        <button id="sign-out" type="button" hidden>Sign out</button>
      </section>`;

export class Access {
  constructor(panel) {
    this.panel = panel;
    this.client = panel.client;
    this.me = undefined;
    this.refused = false;
    const { $ } = panel;
    $('#sign-in').addEventListener('submit', (event) => { event.preventDefault(); this.signIn($('#token').value.trim()); });
    $('#sign-out').addEventListener('click', () => this.signOut());
  }

  // What the token may do: GET /api/me says; a server without it lets any token try, and a refused
  // write (403) makes the panel read-only.
  get can() {
    if (this.me) return this.me.can ?? {};
    const write = Boolean(this.client.token) && !this.refused;
    return { read: true, create: write, editOwn: write, editAny: write, restore: false, admin: false };
  }

  get canEdit() { return Boolean(this.can.create); }

  // Edit and delete: anyone's with editAny, one's own with editOwn.
  mayChange(entry) {
    const can = this.can;
    return Boolean(can.editAny || (can.editOwn && (!this.me || entry.annotation.creator?.name === this.me.user)));
  }

  // Asks the server who the current token is (null me: a server without GET /api/me).
  async identify() {
    this.me = await this.client.me();
    this.refused = false;
    return this.me;
  }

  async signIn(token) {
    if (!token) return;
    this.client.setToken(token);
    try {
      const me = await this.identify();
      if (me && !me.authenticated) throw new ApiError(401, 'unknown token');
      if (!me) await this.client.verifyToken();
      this.show();
    } catch (error) {
      this.client.setToken('');
      await this.identify().catch(() => { this.me = null; });
      this.show(error.status === 401 ? 'That token is unknown to the server.' : error.message);
    }
  }

  async signOut() {
    this.client.setToken('');
    await this.identify().catch(() => { this.me = null; });
    this.show();
  }

  show(problem = '') {
    const { $ } = this.panel;
    const signedIn = Boolean(this.client.token);
    const can = this.can;
    $('#sign-in').hidden = signedIn;
    $('#sign-out').hidden = !signedIn;
    let text;
    if (!signedIn) {
      text = can.read === false ? 'Sign in to see the atlas.' : 'Read-only: sign in with a surveyor token to draw and save annotations.';
    } else if (this.me) {
      const allowed = [
        can.create && 'draw and save annotations',
        can.editAny ? 'edit and delete anyone\'s' : can.editOwn && 'edit and delete your own',
        can.restore && 'restore deleted ones',
        can.admin && 'administer the atlas',
      ].filter(Boolean);
      text = `Signed in as ${this.me.user} (${this.me.role}): ${allowed.length ? `you can ${allowed.join(', ')}` : 'read-only'}.`;
    } else if (this.refused) {
      text = 'Signed in, read-only: the server refused a write with this token.';
    } else {
      text = 'Signed in: you can draw and save annotations.';
    }
    const status = $('#access-status');
    status.textContent = problem ? `${problem} ${text}` : text;
    status.className = this.canEdit ? 'ok' : 'readonly';
    status.dataset.role = (signedIn && this.me?.role) || '';
    this.panel.accessChanged();
  }

  // A write came back 403: ask again what the token may do (the server without /api/me: nothing).
  async refusedWrite() {
    await this.identify().catch(() => {});
    if (!this.me) this.refused = true;
    this.show();
  }
}
