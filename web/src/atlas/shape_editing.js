// Changing the selected annotation's shape on the surface — redrawn with its own tool, or its
// vertices dragged, inserted and removed — and deleting it; each saved with If-Match.
import { formatMetres, pointsFromSelector, polylineLength, selectorFromPoints } from '../annotation_geometry.js';
import { VertexEditor } from '../vertex_editor.js';

export const vertexEditHtml = () => `
      <section id="vertex-edit" hidden>
        <h3>Editing vertices</h3>
        <div class="help">Drag a vertex along the surface; drag or click an edge's midpoint to add one; click a vertex and
          press Delete to remove it. Ctrl+Z undoes, Esc cancels, Enter saves.</div>
        <div id="vertex-info"></div>
        <div class="buttons"><button type="button" id="vertex-save">Save shape</button><button type="button" id="vertex-remove">Remove vertex</button>
          <button type="button" id="vertex-undo">Undo</button><button type="button" id="vertex-cancel">Cancel</button></div>
      </section>`;

export class ShapeEditing {
  constructor(panel) {
    this.panel = panel;
    this.redrawing = null;       // { id, etag, kind } of the annotation whose shape is being redrawn
    this.vertexEditing = null;   // { id, etag, kind } of the annotation whose vertices are being edited
    const { $, canvas, picker, navigation } = panel;
    this.vertices = new VertexEditor(canvas, picker, navigation.camera, {
      onChange: (state) => this.verticesChanged(state),
      onSave: () => this.saveVertices(),
      onEnd: () => this.verticesEnded(),
    });
    $('#vertex-save').addEventListener('click', () => this.saveVertices());
    $('#vertex-remove').addEventListener('click', () => this.vertices.removeSelected());
    $('#vertex-undo').addEventListener('click', () => this.vertices.undo());
    $('#vertex-cancel').addEventListener('click', () => this.vertices.cancel());
  }

  // A token that may no longer change the annotation being edited ends the edit.
  accessChanged() {
    const { access, list } = this.panel;
    if (this.vertices.active && !access.mayChange(list.entries.find((e) => e.id === this.vertexEditing?.id) ?? { annotation: {} })) this.vertices.cancel();
  }

  // Redraws the selected annotation's shape with its own tool; saved with If-Match on finish.
  async startRedraw() {
    const { panel } = this;
    const selected = await panel.fetchSelected();
    if (!selected) return;
    const { entry, fresh: { etag } } = selected;
    panel.form.close();
    panel.tools.drawing.start(entry.kind);
    this.redrawing = { id: entry.id, etag, kind: entry.kind };
    panel.$('#save-result').textContent = `Redrawing the ${entry.kind === 'polygon' ? 'area' : entry.kind === 'line' ? 'crack' : 'point'}: finish to save, Cancel keeps the old shape.`;
  }

  async saveShape(points) {
    const { id, etag, kind } = this.redrawing;
    this.redrawing = null;
    await this.panel.patchAndShow(id, etag, { target: { selector: selectorFromPoints(kind, points) } }, kind, {
      saved: 'Shape saved', stale: 'Shape not saved: someone changed this annotation meanwhile.', failed: 'Shape not saved' });
  }

  // —— editing the vertices of the selection on the surface ——
  async startVertexEdit() {
    const { panel } = this;
    const selected = await panel.fetchSelected();
    if (!selected) return;
    const { entry, fresh } = selected;
    const shape = pointsFromSelector(fresh.json.target?.selector);
    if (!shape) { panel.$('#save-result').textContent = 'This annotation\'s shape cannot be edited here.'; return; }
    panel.tools.drawing.cancel();
    panel.form.close();
    this.vertexEditing = { id: entry.id, etag: fresh.etag, kind: shape.kind };
    panel.$('#save-result').textContent = '';
    this.vertices.start(shape.kind, shape.points);
  }

  verticesChanged({ kind, points, selected, changed }) {
    const { navigation, tools, layer, $ } = this.panel;
    const editing = Boolean(kind);
    navigation.capturePointer = !editing && !tools.drawing.tool;
    $('#vertex-edit').hidden = !editing;
    layer.setEditing(editing ? this.vertexEditing.id : null, kind, points, selected, editing ? this.vertices.midpoints().map((m) => m.point) : []);
    if (!editing) return;
    $('#vertex-save').disabled = !changed;
    $('#vertex-remove').disabled = !this.vertices.canRemove();
    $('#vertex-undo').disabled = this.vertices.history.length === 0;
    const length = polylineLength(points, kind === 'polygon');
    $('#vertex-info').textContent = `${points.length} vertices${kind === 'point' ? '' : `, ${kind === 'polygon' ? 'perimeter' : 'length'} ${formatMetres(length)} (picked)`}${
      selected >= 0 ? `; vertex ${selected + 1} chosen` : ''}${changed ? ', changed' : ''}`;
  }

  verticesEnded() {
    if (!this.vertexEditing) return;
    this.vertexEditing = null;
  }

  async saveVertices() {
    if (!this.vertexEditing || !this.vertices.changed) return;
    const { $ } = this.panel;
    const { id, etag, kind } = this.vertexEditing;
    const selector = selectorFromPoints(kind, this.vertices.points);
    $('#vertex-save').disabled = true;
    const saved = await this.panel.patchAndShow(id, etag, { target: { selector } }, kind, {
      saved: 'Vertices saved',
      stale: 'Vertices not saved: someone changed this annotation since you started editing. Cancel and edit again to see their version.',
      failed: 'Vertices not saved',
      onSaved: () => this.vertices.stop() });
    if (!saved) $('#vertex-save').disabled = false;
  }

  // The first click asks for confirmation and remembers the version being deleted.
  async deleteSelected(button) {
    const { panel } = this;
    const { list, client, vocabulary, $ } = panel;
    const entry = list.entries.find((e) => e.id === list.selected);
    if (!entry) return;
    if (!button.dataset.etag) {
      const selected = await panel.fetchSelected();
      if (!selected) return;
      button.dataset.etag = selected.fresh.etag;
      button.textContent = 'Confirm delete';
      return;
    }
    try {
      await client.remove(entry.id, button.dataset.etag);
      $('#save-result').textContent = `Deleted ${vocabulary.label(entry.concept)}.`;
      $('#save-result').className = 'ok';
      list.selected = null;
      await list.reload();
    } catch (error) {
      $('#save-result').className = 'readonly';
      $('#save-result').textContent = error.status === 412
        ? 'Not deleted: someone changed this annotation meanwhile.' : `Not deleted: ${error.message}`;
      delete button.dataset.etag;
      button.textContent = 'Delete';
    }
  }
}
