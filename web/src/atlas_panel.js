// The deterioration atlas panel: sign in with a token, draw and save annotations, the legend, the
// filtered list of the tileset's annotations, the selection and the measuring tool.
import { Box3, Vector3 } from 'three';
import { ApiError } from './api.js';
import {
  centroid, formatMetres, formatSquareMetres, pointsFromSelector, polylineLength, ringNormal, selectorFromPoints,
} from './annotation_geometry.js';
import { DrawingTool, measureSummary } from './drawing.js';
import { VertexEditor } from './vertex_editor.js';
import { statisticsHtml } from './statistics.js';
import { escapeHtml } from './vocabulary.js';

// Campaign comparison classes (the annotation of the later campaign; earlier ones grey).
const CHANGE_COLOURS = { new: '#ff3b30', grown: '#ff9500', shrunk: '#34c759', unchanged: '#8e8e93', resolved: '#0a84ff' };
const TOOL_NAMES = { point: 'Point', line: 'Crack (polyline)', polygon: 'Area (polygon)', measure: 'Measure' };
const TOOL_HINTS = {
  point: 'Click the surface to place the point.',
  line: 'Click along the crack; Enter or double-click finishes, Backspace undoes, Esc cancels.',
  polygon: 'Click the outline of the area; Enter or double-click finishes, Backspace undoes, Esc cancels.',
  measure: 'Click two or more points on the surface; Enter finishes the polyline, Esc stops measuring.',
};

function bodyOf(annotation, purpose) {
  const bodies = Array.isArray(annotation.body) ? annotation.body : [annotation.body];
  return bodies.find((body) => body && body.purpose === purpose) || null;
}

export function describeMeasurement(annotation, kind) {
  const m = annotation.measurement;
  if (!m || kind === 'point') return '';
  const onSurface = typeof m.method === 'string' && m.method.startsWith('surface');
  const how = onSurface ? 'on the full-resolution surface' : 'from the vertices (not measured on the surface)';
  return kind === 'polygon' ? `area ${formatSquareMetres(m.area)} ${how}` : `length ${formatMetres(m.length)} ${how}`;
}

export class AtlasPanel {
  constructor(element, { client, vocabulary, layer, picker, navigation, canvas, tooltip }) {
    Object.assign(this, { element, client, vocabulary, layer, picker, navigation, canvas, tooltip });
    this.entries = [];
    this.selected = null;
    this.pending = null;       // finished drawing waiting for the form
    this.editing = null;       // { id, etag } of the annotation the form edits
    this.queries = 0;
    this.redrawing = null;     // { id, etag, kind } of the annotation whose shape is being redrawn
    layer.setFamilies(vocabulary.families);

    element.innerHTML = `
      <h2>Deterioration atlas</h2>
      <section id="access">
        <div id="access-status"></div>
        <form id="sign-in"><input id="token" type="password" placeholder="API token" autocomplete="off">
          <button type="submit">Sign in</button></form>
        <button id="sign-out" type="button" hidden>Sign out</button>
      </section>
      <section id="tools">
        <div class="buttons">${Object.entries(TOOL_NAMES).map(([tool, name]) => `<button type="button" data-tool="${tool}">${name}</button>`).join('')}</div>
        <div class="buttons"><button type="button" id="undo">Undo</button><button type="button" id="cancel">Cancel</button>
          <button type="button" id="finish">Finish</button></div>
        <div id="tool-hint" class="help"></div>
        <div id="measure-result"></div>
      </section>
      <form id="annotation-form" hidden>
        <div id="form-geometry" class="help"></div>
        <label for="concept-search">disease</label>
        <input id="concept-search" type="search" placeholder="search 裂隙, crack, flaking …">
        <select id="concept" size="6" required>${vocabulary.optionsHtml()}</select>
        <label for="severity">severity</label>
        <select id="severity">${[1, 2, 3, 4, 5].map((s) => `<option value="${s}"${s === 3 ? ' selected' : ''}>${s}</option>`).join('')}</select>
        <label for="campaign">campaign</label>
        <input id="campaign" type="text" required value="${new Date().getFullYear()}">
        <label for="description">description</label>
        <textarea id="description" rows="2"></textarea>
        <div class="buttons"><button type="submit" id="save">Save</button><button type="button" id="discard">Discard</button></div>
      </form>
      <div id="save-result"></div>
      <section id="selection" hidden></section>
      <section id="vertex-edit" hidden>
        <h3>Editing vertices</h3>
        <div class="help">Drag a vertex along the surface; drag or click an edge's midpoint to add one; click a vertex and
          press Delete to remove it. Ctrl+Z undoes, Esc cancels, Enter saves.</div>
        <div id="vertex-info"></div>
        <div class="buttons"><button type="button" id="vertex-save">Save shape</button><button type="button" id="vertex-remove">Remove vertex</button>
          <button type="button" id="vertex-undo">Undo</button><button type="button" id="vertex-cancel">Cancel</button></div>
      </section>
      <section id="legend"><h3>Legend</h3>${vocabulary.families.map((family) => `
        <div class="legend-item"><span class="swatch" style="background:${layer.colourOf(family)}"></span>${escapeHtml(vocabulary.label(family))}</div>`).join('')}
      </section>
      <section id="list">
        <h3>Annotations <span id="list-count"></span></h3>
        <div class="filters">
          <input id="filter-q" type="search" placeholder="text">
          <select id="filter-family"><option value="">any family</option>${vocabulary.families.map((f) => `<option value="${escapeHtml(f)}">${escapeHtml(vocabulary.label(f))}</option>`).join('')}</select>
          <select id="filter-concept"><option value="">any disease</option>${vocabulary.optionsHtml()}</select>
          <select id="filter-severity"><option value="">any severity</option>${[1, 2, 3, 4, 5].map((s) => `<option value="${s}-5">≥ ${s}</option>`).join('')}</select>
          <input id="filter-campaign" type="search" placeholder="campaign">
          <select id="filter-zone" hidden><option value="">any zone</option></select>
          <input id="filter-creator" type="search" placeholder="creator">
          <label class="check"><input id="filter-in-view" type="checkbox"> in view</label>
        </div>
        <ul id="annotation-list"></ul>
      </section>
      <details id="statistics"><summary>Statistics</summary><div id="charts"></div>
        <h3>Compare campaigns</h3>
        <div class="filters"><select id="compare-from"></select><select id="compare-to"></select></div>
        <div class="buttons"><button type="button" id="compare">Compare</button></div>
        <label class="check"><input id="compare-colour" type="checkbox"> colour the annotations by change</label>
        <div id="comparison"></div>
      </details>`;
    this.$ = (selector) => element.querySelector(selector);

    this.drawing = new DrawingTool(canvas, picker, {
      onChange: (state) => this.drawingChanged(state),
      onFinish: (drawing) => this.drawingFinished(drawing),
      onClick: (x, y) => { if (!this.vertices.active) this.select(this.layer.hitTest(x, y, canvas)?.id ?? null); },
    });
    this.vertexEditing = null;   // { id, etag, kind } of the annotation whose vertices are being edited
    this.vertices = new VertexEditor(canvas, picker, navigation.camera, {
      onChange: (state) => this.verticesChanged(state),
      onSave: () => this.saveVertices(),
      onEnd: () => this.verticesEnded(),
    });
    this.$('#vertex-save').addEventListener('click', () => this.saveVertices());
    this.$('#vertex-remove').addEventListener('click', () => this.vertices.removeSelected());
    this.$('#vertex-undo').addEventListener('click', () => this.vertices.undo());
    this.$('#vertex-cancel').addEventListener('click', () => this.vertices.cancel());
    for (const button of element.querySelectorAll('[data-tool]')) {
      // Blurred so that Enter (finish) does not press the tool button again.
      button.addEventListener('click', () => { button.blur(); this.startTool(button.dataset.tool); });
    }
    this.$('#undo').addEventListener('click', () => this.drawing.undo());
    this.$('#cancel').addEventListener('click', () => this.drawing.cancel());
    this.$('#finish').addEventListener('click', () => this.drawing.finish());

    this.$('#sign-in').addEventListener('submit', (event) => { event.preventDefault(); this.signIn(this.$('#token').value.trim()); });
    this.$('#sign-out').addEventListener('click', () => this.signOut());
    this.$('#concept-search').addEventListener('input', () => this.filterConcepts());
    this.$('#annotation-form').addEventListener('submit', (event) => { event.preventDefault(); this.save(); });
    this.$('#discard').addEventListener('click', () => this.closeForm());

    let debounce = 0;
    const refilter = () => { clearTimeout(debounce); debounce = setTimeout(() => this.reload(), 250); };
    for (const input of element.querySelectorAll('.filters input')) input.addEventListener('input', refilter);
    for (const select of element.querySelectorAll('.filters select, .filters input[type=checkbox]')) {
      select.addEventListener('change', () => this.reload());
    }

    addEventListener('keydown', (event) => {
      if (event.code === 'Escape' && !event.defaultPrevented && !this.drawing.tool && !(event.target instanceof HTMLInputElement)) this.select(null);
    });
    // "In view" follows what the camera sees: a new query once the view box has changed, whether the
    // camera moved or finer tiles arrived (the box ends at the farthest surface seen, and surfaces
    // not loaded yet are seen through).
    let lastView = '';
    setInterval(() => {
      if (!this.$('#filter-in-view').checked) { lastView = ''; return; }
      if (this.navigation.flight) return;
      const view = this.viewBox();
      if (view !== lastView) { lastView = view; this.reload(); }
    }, 600);
    this.$('#compare').addEventListener('click', () => this.compare());
    this.$('#compare-colour').addEventListener('change', () => this.colourByChange());
    canvas.addEventListener('pointermove', (event) => this.hover(event));
    canvas.addEventListener('pointerleave', () => { this.tooltip.hidden = true; });

    this.showAccess();
    this.drawingChanged({ tool: null, points: [] });
  }

  // —— access ——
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
      this.showAccess();
    } catch (error) {
      this.client.setToken('');
      await this.identify().catch(() => { this.me = null; });
      this.showAccess(error.status === 401 ? 'That token is unknown to the server.' : error.message);
    }
  }

  async signOut() {
    this.client.setToken('');
    await this.identify().catch(() => { this.me = null; });
    this.showAccess();
  }

  showAccess(problem = '') {
    const signedIn = Boolean(this.client.token);
    const can = this.can;
    this.$('#sign-in').hidden = signedIn;
    this.$('#sign-out').hidden = !signedIn;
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
    const status = this.$('#access-status');
    status.textContent = problem ? `${problem} ${text}` : text;
    status.className = this.canEdit ? 'ok' : 'readonly';
    status.dataset.role = (signedIn && this.me?.role) || '';
    for (const button of this.element.querySelectorAll('[data-tool]')) {
      const drawingTool = button.dataset.tool !== 'measure';
      button.disabled = drawingTool && !this.canEdit;
      button.title = button.disabled ? 'Sign in with a surveyor token to draw' : '';
    }
    if (!this.canEdit && this.drawing && this.drawing.tool && this.drawing.tool !== 'measure') this.drawing.cancel();
    if (this.vertices?.active && !this.mayChange(this.entries.find((e) => e.id === this.vertexEditing?.id) ?? { annotation: {} })) this.vertices.cancel();
    if (this.entries) this.renderSelection();
  }

  // A write came back 403: ask again what the token may do (the server without /api/me: nothing).
  async refusedWrite() {
    await this.identify().catch(() => {});
    if (!this.me) this.refused = true;
    this.showAccess();
  }

  // —— drawing ——
  startTool(tool) {
    this.vertices.cancel();
    this.redrawing = null;
    this.closeForm();
    this.layer.setMeasure([]);
    this.$('#measure-result').textContent = '';
    this.drawing.start(tool);
  }

  drawingChanged({ tool, points }) {
    if (!tool && this.redrawing && !this.drawing.finishing) this.redrawing = null;
    this.navigation.capturePointer = !tool;   // clicks place vertices instead of locking the mouse
    for (const button of this.element.querySelectorAll('[data-tool]')) button.classList.toggle('active', button.dataset.tool === tool);
    this.$('#undo').disabled = !tool || points.length === 0;
    this.$('#cancel').disabled = !tool;
    this.$('#finish').disabled = !this.drawing.canFinish() || tool === 'point';
    this.$('#tool-hint').textContent = tool ? `${TOOL_HINTS[tool]} ${points.length} vertices.` : '';
    if (tool === 'measure') {
      if (points.length) this.layer.setMeasure(points);
      this.showMeasure(points);
    } else {
      this.layer.setDraft(tool, points);
      if (!tool) this.layer.setMeasure([]);
    }
  }

  showMeasure(points) {
    const summary = measureSummary(points);
    if (!summary) return;
    this.$('#measure-result').innerHTML = `<dl>
      <dt>last segment</dt><dd data-measure="segment">${formatMetres(summary.segment)}</dd>
      <dt>along the polyline</dt><dd data-measure="along">${formatMetres(summary.along)}</dd>
      <dt>first to last</dt><dd data-measure="straight">${formatMetres(summary.straight)}</dd></dl>
      <div class="help">measured between picked points of the loaded surface</div>`;
  }

  // Two picked points: the server also measures the path along the full-resolution surface.
  async showSurfaceDistance(a, b) {
    const row = document.createElement('div');
    row.className = 'help';
    row.textContent = 'along the full-resolution surface: measuring …';
    this.$('#measure-result').append(row);
    try {
      const d = await this.client.distance(a, b);
      row.innerHTML = d.alongSurface == null ? 'the server could not follow the surface between these points'
        : `along the full-resolution surface (server): <span data-measure="surface">${formatMetres(d.alongSurface)}</span>`;
    } catch (error) {
      row.textContent = error.message;
    }
  }

  drawingFinished({ kind, points }) {
    if (kind === 'measure') {
      this.showMeasure(points);
      this.drawingChanged({ tool: 'measure', points: [] });
      if (points.length === 2) this.showSurfaceDistance(points[0], points[1]);
      return;
    }
    if (this.redrawing) { this.saveShape(points); return; }
    this.pending = { kind, points: points.map((p) => p.clone()) };
    this.layer.setDraft(kind, this.pending.points);
    const length = polylineLength(points, kind === 'polygon');
    this.$('#form-geometry').textContent = kind === 'point' ? 'point' : `${kind === 'polygon' ? 'area, perimeter' : 'crack, length'} ${formatMetres(length)} over ${points.length} vertices (picked)`;
    this.$('#annotation-form').hidden = false;
    this.$('#save-result').textContent = '';
    this.$('#concept-search').focus();
  }

  filterConcepts() {
    const select = this.$('#concept');
    const chosen = select.value;
    select.innerHTML = this.vocabulary.optionsHtml(this.$('#concept-search').value);
    if ([...select.options].some((o) => o.value === chosen)) select.value = chosen;
    else if (select.options.length) select.selectedIndex = 0;
  }

  closeForm() {
    this.pending = null;
    this.editing = null;
    this.$('#save').textContent = 'Save';
    this.$('#annotation-form').hidden = true;
    this.layer.setDraft(null, []);
  }

  async save() {
    if (this.editing) { await this.saveEdit(); return; }
    if (!this.pending) return;
    const concept = this.$('#concept').value;
    if (!concept) { this.$('#save-result').textContent = 'Choose a disease first.'; return; }
    const body = this.formBodies(concept);
    const annotation = {
      '@context': 'http://www.w3.org/ns/anno.jsonld',
      type: 'Annotation',
      motivation: 'assessing',
      body,
      target: {
        source: this.client.tilesetUrl,
        selector: selectorFromPoints(this.pending.kind, this.pending.points),
        state: { type: 'TimeState', campaign: this.$('#campaign').value.trim() },
      },
    };
    this.$('#save').disabled = true;
    try {
      const { json } = await this.client.create(annotation);
      const kind = this.pending.kind;
      this.closeForm();
      this.$('#save-result').innerHTML = `Saved ${escapeHtml(this.vocabulary.label(concept))}<span data-measured>${
        describeMeasurement(json, kind) ? `: ${escapeHtml(describeMeasurement(json, kind))}` : ''}</span>.`;
      this.$('#save-result').className = 'ok';
      await this.reload();
      this.select(json.id);
    } catch (error) {
      if (error instanceof ApiError && error.status === 403) this.refusedWrite();
      this.$('#save-result').textContent = `Not saved: ${error.message}`;
      this.$('#save-result').className = 'readonly';
    } finally {
      this.$('#save').disabled = false;
    }
  }

  formBodies(concept) {
    const description = this.$('#description').value.trim();
    const body = [
      { type: 'SpecificResource', purpose: 'classifying', source: concept },
      { type: 'Assessment', purpose: 'assessing', severity: Number(this.$('#severity').value) },
    ];
    if (description) {
      body.push({ type: 'TextualBody', purpose: 'describing', value: description, language: /[\u3400-\u9fff]/.test(description) ? 'zh' : 'en' });
    }
    return body;
  }

  // —— editing and deleting the selection (If-Match: the version the editor started from) ——
  // The selected entry and its current version from the server ({ entry, fresh }), or null
  // (nothing selected, or the server's error shown).
  async fetchSelected() {
    const entry = this.entries.find((e) => e.id === this.selected);
    if (!entry) return null;
    try {
      return { entry, fresh: await this.client.get(entry.id) };
    } catch (error) {
      this.$('#save-result').textContent = error.message;
      return null;
    }
  }

  // PATCHes with If-Match and shows the outcome: `saved` prefixes the measurement on success,
  // `stale` explains a 412; `onSaved` runs as soon as the server stored it. Returns the stored
  // annotation, or null when it was not saved.
  async patchAndShow(id, etag, patch, kind, { saved, stale, failed, onSaved }) {
    try {
      const { json } = await this.client.patch(id, etag, patch);
      onSaved?.();
      const measured = describeMeasurement(json, kind);
      this.$('#save-result').innerHTML = `${saved}<span data-measured>${measured ? `: ${escapeHtml(measured)}` : ''}</span>.`;
      this.$('#save-result').className = 'ok';
      await this.reload();
      this.select(json.id);
      return json;
    } catch (error) {
      this.$('#save-result').className = 'readonly';
      this.$('#save-result').textContent = error.status === 412 ? stale : `${failed}: ${error.message}`;
      if (error.status === 403) this.refusedWrite();
      return null;
    }
  }

  async startEdit() {
    const selected = await this.fetchSelected();
    if (!selected) return;
    const { entry, fresh } = selected;
    const a = fresh.json;
    this.drawing.cancel();
    this.closeForm();
    this.editing = { id: entry.id, etag: fresh.etag, kind: entry.kind };
    this.$('#concept-search').value = '';
    this.filterConcepts();
    this.$('#concept').value = bodyOf(a, 'classifying')?.source ?? '';
    this.$('#severity').value = String(bodyOf(a, 'assessing')?.severity ?? 3);
    this.$('#campaign').value = a.target.state?.campaign ?? '';
    this.$('#description').value = bodyOf(a, 'describing')?.value ?? '';
    this.$('#form-geometry').textContent = `editing ${this.vocabulary.label(entry.concept)}`;
    this.$('#save').textContent = 'Save changes';
    this.$('#annotation-form').hidden = false;
    this.$('#save-result').textContent = '';
  }

  // Redraws the selected annotation's shape with its own tool; saved with If-Match on finish.
  async startRedraw() {
    const selected = await this.fetchSelected();
    if (!selected) return;
    const { entry, fresh: { etag } } = selected;
    this.closeForm();
    this.drawing.start(entry.kind);
    this.redrawing = { id: entry.id, etag, kind: entry.kind };
    this.$('#save-result').textContent = `Redrawing the ${entry.kind === 'polygon' ? 'area' : entry.kind === 'line' ? 'crack' : 'point'}: finish to save, Cancel keeps the old shape.`;
  }

  async saveShape(points) {
    const { id, etag, kind } = this.redrawing;
    this.redrawing = null;
    await this.patchAndShow(id, etag, { target: { selector: selectorFromPoints(kind, points) } }, kind, {
      saved: 'Shape saved', stale: 'Shape not saved: someone changed this annotation meanwhile.', failed: 'Shape not saved' });
  }

  // —— editing the vertices of the selection on the surface, saved with If-Match ——
  async startVertexEdit() {
    const selected = await this.fetchSelected();
    if (!selected) return;
    const { entry, fresh } = selected;
    const shape = pointsFromSelector(fresh.json.target?.selector);
    if (!shape) { this.$('#save-result').textContent = 'This annotation\'s shape cannot be edited here.'; return; }
    this.drawing.cancel();
    this.closeForm();
    this.vertexEditing = { id: entry.id, etag: fresh.etag, kind: shape.kind };
    this.$('#save-result').textContent = '';
    this.vertices.start(shape.kind, shape.points);
  }

  verticesChanged({ kind, points, selected, changed }) {
    const editing = Boolean(kind);
    this.navigation.capturePointer = !editing && !this.drawing.tool;
    this.$('#vertex-edit').hidden = !editing;
    this.layer.setEditing(editing ? this.vertexEditing.id : null, kind, points, selected, editing ? this.vertices.midpoints().map((m) => m.point) : []);
    if (!editing) return;
    this.$('#vertex-save').disabled = !changed;
    this.$('#vertex-remove').disabled = !this.vertices.canRemove();
    this.$('#vertex-undo').disabled = this.vertices.history.length === 0;
    const length = polylineLength(points, kind === 'polygon');
    this.$('#vertex-info').textContent = `${points.length} vertices${kind === 'point' ? '' : `, ${kind === 'polygon' ? 'perimeter' : 'length'} ${formatMetres(length)} (picked)`}${
      selected >= 0 ? `; vertex ${selected + 1} chosen` : ''}${changed ? ', changed' : ''}`;
  }

  verticesEnded() {
    if (!this.vertexEditing) return;
    this.vertexEditing = null;
  }

  async saveVertices() {
    if (!this.vertexEditing || !this.vertices.changed) return;
    const { id, etag, kind } = this.vertexEditing;
    const selector = selectorFromPoints(kind, this.vertices.points);
    this.$('#vertex-save').disabled = true;
    const saved = await this.patchAndShow(id, etag, { target: { selector } }, kind, {
      saved: 'Vertices saved',
      stale: 'Vertices not saved: someone changed this annotation since you started editing. Cancel and edit again to see their version.',
      failed: 'Vertices not saved',
      onSaved: () => this.vertices.stop() });
    if (!saved) this.$('#vertex-save').disabled = false;
  }

  async saveEdit() {
    const { id, etag, kind } = this.editing;
    const concept = this.$('#concept').value;
    if (!concept) { this.$('#save-result').textContent = 'Choose a disease first.'; return; }
    const patch = { body: this.formBodies(concept), target: { state: { campaign: this.$('#campaign').value.trim() } } };
    await this.patchAndShow(id, etag, patch, kind, {
      saved: `Updated ${escapeHtml(this.vocabulary.label(concept))}`,
      stale: 'Not saved: someone changed this annotation since you opened it. Open it again to see their version.',
      failed: 'Not saved',
      onSaved: () => this.closeForm() });
  }

  async deleteSelected(button) {
    const entry = this.entries.find((e) => e.id === this.selected);
    if (!entry) return;
    if (!button.dataset.etag) {
      // First click asks for confirmation and remembers the version being deleted.
      const selected = await this.fetchSelected();
      if (!selected) return;
      button.dataset.etag = selected.fresh.etag;
      button.textContent = 'Confirm delete';
      return;
    }
    try {
      await this.client.remove(entry.id, button.dataset.etag);
      this.$('#save-result').textContent = `Deleted ${this.vocabulary.label(entry.concept)}.`;
      this.$('#save-result').className = 'ok';
      this.selected = null;
      await this.reload();
    } catch (error) {
      this.$('#save-result').className = 'readonly';
      this.$('#save-result').textContent = error.status === 412
        ? 'Not deleted: someone changed this annotation meanwhile.' : `Not deleted: ${error.message}`;
      delete button.dataset.etag;
      button.textContent = 'Delete';
    }
  }

  // —— campaign comparison: new / grown / shrunk / unchanged / resolved, optionally coloured in 3D ——
  async compare() {
    const from = this.$('#compare-from').value, to = this.$('#compare-to').value;
    const out = this.$('#comparison');
    if (!from || !to || from === to) { out.textContent = 'Choose two different campaigns.'; return; }
    try {
      this.comparison = await this.client.compare(from, to);
    } catch (error) {
      out.textContent = error.message;
      return;
    }
    const c = this.comparison.counts;
    out.innerHTML = `<dl>${['new', 'grown', 'shrunk', 'unchanged', 'resolved'].map((k) => `
      <dt><span class="swatch" style="background:${CHANGE_COLOURS[k]}"></span>${k}</dt><dd data-change="${k}">${c[k]}</dd>`).join('')}
      <dt>area change</dt><dd>${formatSquareMetres(this.comparison.areaChange)}</dd>
      <dt>length change</dt><dd>${formatMetres(this.comparison.lengthChange)}</dd></dl>`;
    this.colourByChange();
  }

  colourByChange() {
    if (!this.$('#compare-colour').checked || !this.comparison) { this.layer.setColourOverride(null); return; }
    const colours = new Map();
    for (const item of this.comparison.new) colours.set(item.id, CHANGE_COLOURS.new);
    for (const item of this.comparison.resolved) colours.set(item.id, CHANGE_COLOURS.resolved);
    for (const item of this.comparison.continued) {
      colours.set(item.to, CHANGE_COLOURS[item.change]);
      colours.set(item.from, CHANGE_COLOURS.unchanged);
    }
    this.layer.setColourOverride(colours);
  }

  async showStatistics() {
    try {
      const stats = await this.client.statistics(this.filters());
      const campaigns = stats.byCampaign.map((g) => g.campaign).filter(Boolean);
      for (const [id, pick] of [['#compare-from', 0], ['#compare-to', campaigns.length - 1]]) {
        const select = this.$(id);
        const chosen = select.value;
        select.innerHTML = campaigns.map((c) => `<option>${escapeHtml(c)}</option>`).join('');
        select.value = campaigns.includes(chosen) ? chosen : campaigns[Math.max(pick, 0)] ?? '';
      }
      // The zones the server groups by become the zone filter's choices (shown once there are any).
      this.zones ??= new Set();
      for (const g of stats.byZone ?? []) if (g.zone) this.zones.add(g.zone);
      const zoneFilter = this.$('#filter-zone');
      if (this.zones.size > zoneFilter.options.length - 1) {
        const chosen = zoneFilter.value;
        zoneFilter.innerHTML = `<option value="">any zone</option>${[...this.zones].sort().map((z) => `<option>${escapeHtml(z)}</option>`).join('')}`;
        zoneFilter.value = chosen;
      }
      zoneFilter.hidden = this.zones.size === 0;
      this.$('#charts').innerHTML = statisticsHtml(stats, this.vocabulary, (family) => this.layer.colourOf(family));
    } catch (error) {
      this.$('#charts').textContent = error.message;
    }
  }

  // —— list, selection, hover ——
  filters() {
    return {
      q: this.$('#filter-q').value.trim(),
      family: this.$('#filter-family').value,
      concept: this.$('#filter-concept').value,
      severity: this.$('#filter-severity').value,
      campaign: this.$('#filter-campaign').value.trim(),
      zone: this.$('#filter-zone').value,
      creator: this.$('#filter-creator').value.trim(),
      bbox: this.$('#filter-in-view').checked ? this.viewBox() : '',
    };
  }

  // The box around what the camera sees: the frustum cut at the farthest surface seen on a 5×5 grid
  // of rays, within the site's bounds (a box, so it may hold a little more than the view).
  viewBox() {
    const camera = this.navigation.camera;
    const rect = this.canvas.getBoundingClientRect();
    let far = 0;
    for (let i = 0; i < 5; i++) {
      for (let j = 0; j < 5; j++) {
        const hit = this.picker.pick(rect.left + ((i + 0.5) / 5) * rect.width, rect.top + ((j + 0.5) / 5) * rect.height);
        if (hit) far = Math.max(far, hit.distance);
      }
    }
    const box = new Box3().expandByPoint(camera.position);
    if (far > 0) {
      const forward = camera.getWorldDirection(new Vector3());
      for (const [x, y] of [[-1, -1], [1, -1], [1, 1], [-1, 1]]) {
        const corner = new Vector3(x, y, 0.5).unproject(camera).sub(camera.position);
        box.expandByPoint(camera.position.clone().addScaledVector(corner, (far * 1.05) / corner.dot(forward)));
      }
    }
    if (this.navigation.bounds) box.intersect(this.navigation.bounds);
    if (box.isEmpty()) box.set(camera.position, camera.position);
    return [...box.min.toArray(), ...box.max.toArray()].map((v) => v.toFixed(3)).join(',');
  }

  async reload() {
    const query = ++this.queries;   // only the latest query's answer is shown
    let items;
    try {
      items = await this.client.list(this.filters());
      if (query !== this.queries) return;
    } catch (error) {
      if (query !== this.queries) return;
      this.$('#list-count').textContent = '';
      this.$('#annotation-list').innerHTML = `<li class="readonly">${escapeHtml(error.message)}</li>`;
      return;
    }
    this.entries = items.map((annotation) => {
      const shape = pointsFromSelector(annotation.target && annotation.target.selector);
      const concept = bodyOf(annotation, 'classifying')?.source ?? '';
      return shape && {
        id: annotation.id, annotation, concept, family: this.vocabulary.familyOf(concept),
        severity: bodyOf(annotation, 'assessing')?.severity ?? null, ...shape,
      };
    }).filter(Boolean);
    this.layer.setAnnotations(this.entries);
    if (this.selected && !this.entries.some((e) => e.id === this.selected)) this.selected = null;
    this.layer.setSelected(this.selected);
    this.renderList();
    this.renderSelection();
    await this.showStatistics();
  }

  renderList() {
    this.$('#list-count').textContent = `(${this.entries.length})`;
    const list = this.$('#annotation-list');
    list.innerHTML = this.entries.map((entry) => `
      <li data-id="${escapeHtml(entry.id)}" class="${entry.id === this.selected ? 'selected' : ''}">
        <span class="swatch" style="background:${this.layer.colourOf(entry.family)}"></span>
        <span class="name">${escapeHtml(this.vocabulary.label(entry.concept))}</span>
        <span class="meta">${entry.severity ? `S${entry.severity} · ` : ''}${escapeHtml(entry.annotation.target.state?.campaign ?? '')}</span>
      </li>`).join('');
    for (const item of list.querySelectorAll('li[data-id]')) {
      item.addEventListener('click', () => { this.select(item.dataset.id); this.flyTo(item.dataset.id); });
    }
  }

  select(id) {
    this.selected = id;
    this.layer.setSelected(id);
    for (const item of this.element.querySelectorAll('#annotation-list li[data-id]')) item.classList.toggle('selected', item.dataset.id === id);
    this.renderSelection();
  }

  renderSelection() {
    const section = this.$('#selection');
    const entry = this.entries.find((e) => e.id === this.selected);
    section.hidden = !entry;
    if (!entry) return;
    const a = entry.annotation;
    const description = bodyOf(a, 'describing')?.value;
    section.innerHTML = `<h3>Selected</h3><dl>
      <dt>disease</dt><dd>${escapeHtml(this.vocabulary.label(entry.concept))}</dd>
      <dt>family</dt><dd>${escapeHtml(this.vocabulary.label(entry.family ?? ''))}</dd>
      <dt>severity</dt><dd>${entry.severity ?? '–'}</dd>
      <dt>campaign</dt><dd>${escapeHtml(a.target.state?.campaign ?? '')}</dd>
      <dt>by</dt><dd>${escapeHtml(a.creator?.name ?? '')}, ${escapeHtml((a.created ?? '').slice(0, 10))}</dd>
      ${entry.kind !== 'point' ? `<dt>measured</dt><dd data-measured>${escapeHtml(describeMeasurement(a, entry.kind))}</dd>` : ''}
      ${description ? `<dt>note</dt><dd>${escapeHtml(description)}</dd>` : ''}</dl>
      ${this.mayChange(entry) ? `<div class="buttons"><button type="button" id="edit">Edit</button><button type="button" id="edit-vertices">Edit vertices</button>
        <button type="button" id="redraw">Redraw shape</button><button type="button" id="delete">Delete</button></div>` : ''}`;
    section.querySelector('#edit')?.addEventListener('click', () => this.startEdit());
    section.querySelector('#edit-vertices')?.addEventListener('click', () => this.startVertexEdit());
    section.querySelector('#redraw')?.addEventListener('click', () => this.startRedraw());
    section.querySelector('#delete')?.addEventListener('click', (event) => this.deleteSelected(event.currentTarget));
  }

  hover(event) {
    if (event.buttons || this.drawing.tool || this.vertices.active) { this.tooltip.hidden = true; return; }
    const entry = this.layer.hitTest(event.clientX, event.clientY, this.canvas);
    this.tooltip.hidden = !entry;
    if (!entry) return;
    this.tooltip.textContent = `${this.vocabulary.label(entry.concept)}${entry.severity ? ` · severity ${entry.severity}` : ''} · ${entry.annotation.target.state?.campaign ?? ''}`;
    this.tooltip.style.left = `${event.clientX + 14}px`;
    this.tooltip.style.top = `${event.clientY + 10}px`;
  }

  // Frames the annotation from the side its surface faces (toward the middle of the site).
  flyTo(id) {
    const entry = this.entries.find((e) => e.id === id);
    if (!entry) return;
    const target = centroid(entry.points);
    const size = Math.max(0.25, ...entry.points.map((p) => p.distanceTo(target)));
    const inside = this.navigation.bounds ? this.navigation.bounds.getCenter(new Vector3()).sub(target) : new Vector3();
    let direction = entry.kind === 'polygon' ? ringNormal(entry.points) : inside.clone();
    if (direction.lengthSq() === 0) direction = this.navigation.camera.position.clone().sub(target);
    direction.normalize();
    if (inside.lengthSq() > 0 && direction.dot(inside) < 0) direction.negate();
    const distance = Math.min(size * 3 + 0.5, inside.length() > 0.5 ? inside.length() * 0.9 : Infinity);
    this.navigation.flyTo(target, target.clone().addScaledVector(direction, distance));
  }
}
