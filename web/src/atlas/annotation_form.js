// The annotation form: a finished drawing becomes a new annotation (disease, severity, campaign,
// note), or the selection's bodies are edited and saved with If-Match.
import { formatMetres, polylineLength, selectorFromPoints } from '../annotation_geometry.js';
import { ApiError } from '../api.js';
import { escapeHtml } from '../vocabulary.js';
import { annotationBodies, bodyOf, describeMeasurement } from './annotation_body.js';

export const formHtml = (vocabulary) => `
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
      </form>`;

export class AnnotationForm {
  constructor(panel) {
    this.panel = panel;
    this.pending = null;   // finished drawing waiting for the form
    this.editing = null;   // { id, etag, kind } of the annotation the form edits
    const { $ } = panel;
    $('#concept-search').addEventListener('input', () => this.filterConcepts());
    $('#annotation-form').addEventListener('submit', (event) => { event.preventDefault(); this.save(); });
    $('#discard').addEventListener('click', () => this.close());
  }

  openNew(kind, points) {
    const { layer, $ } = this.panel;
    this.pending = { kind, points: points.map((p) => p.clone()) };
    layer.setDraft(kind, this.pending.points);
    const length = polylineLength(points, kind === 'polygon');
    $('#form-geometry').textContent = kind === 'point' ? 'point' : `${kind === 'polygon' ? 'area, perimeter' : 'crack, length'} ${formatMetres(length)} over ${points.length} vertices (picked)`;
    $('#annotation-form').hidden = false;
    $('#save-result').textContent = '';
    $('#concept-search').focus();
  }

  filterConcepts() {
    const { vocabulary, $ } = this.panel;
    const select = $('#concept');
    const chosen = select.value;
    select.innerHTML = vocabulary.optionsHtml($('#concept-search').value);
    if ([...select.options].some((o) => o.value === chosen)) select.value = chosen;
    else if (select.options.length) select.selectedIndex = 0;
  }

  close() {
    const { layer, $ } = this.panel;
    this.pending = null;
    this.editing = null;
    $('#save').textContent = 'Save';
    $('#annotation-form').hidden = true;
    layer.setDraft(null, []);
  }

  async save() {
    if (this.editing) { await this.saveEdit(); return; }
    if (!this.pending) return;
    const { client, vocabulary, list, access, $ } = this.panel;
    const concept = $('#concept').value;
    if (!concept) { $('#save-result').textContent = 'Choose a disease first.'; return; }
    const annotation = {
      '@context': 'http://www.w3.org/ns/anno.jsonld',
      type: 'Annotation',
      motivation: 'assessing',
      body: this.bodies(concept),
      target: {
        source: client.tilesetUrl,
        selector: selectorFromPoints(this.pending.kind, this.pending.points),
        state: { type: 'TimeState', campaign: $('#campaign').value.trim() },
      },
    };
    $('#save').disabled = true;
    try {
      const { json } = await client.create(annotation);
      const kind = this.pending.kind;
      this.close();
      $('#save-result').innerHTML = `Saved ${escapeHtml(vocabulary.label(concept))}<span data-measured>${
        describeMeasurement(json, kind) ? `: ${escapeHtml(describeMeasurement(json, kind))}` : ''}</span>.`;
      $('#save-result').className = 'ok';
      await list.reload();
      list.select(json.id);
    } catch (error) {
      if (error instanceof ApiError && error.status === 403) access.refusedWrite();
      $('#save-result').textContent = `Not saved: ${error.message}`;
      $('#save-result').className = 'readonly';
    } finally {
      $('#save').disabled = false;
    }
  }

  bodies(concept) {
    const { $ } = this.panel;
    return annotationBodies({ concept, severity: Number($('#severity').value), description: $('#description').value.trim() });
  }

  // —— editing the selection's bodies (If-Match: the version the form was opened on) ——
  async startEdit() {
    const { panel } = this;
    const selected = await panel.fetchSelected();
    if (!selected) return;
    const { entry, fresh } = selected;
    const a = fresh.json;
    const { $ } = panel;
    panel.tools.drawing.cancel();
    this.close();
    this.editing = { id: entry.id, etag: fresh.etag, kind: entry.kind };
    $('#concept-search').value = '';
    this.filterConcepts();
    $('#concept').value = bodyOf(a, 'classifying')?.source ?? '';
    $('#severity').value = String(bodyOf(a, 'assessing')?.severity ?? 3);
    $('#campaign').value = a.target.state?.campaign ?? '';
    $('#description').value = bodyOf(a, 'describing')?.value ?? '';
    $('#form-geometry').textContent = `editing ${panel.vocabulary.label(entry.concept)}`;
    $('#save').textContent = 'Save changes';
    $('#annotation-form').hidden = false;
    $('#save-result').textContent = '';
  }

  async saveEdit() {
    const { id, etag, kind } = this.editing;
    const { panel } = this;
    const concept = panel.$('#concept').value;
    if (!concept) { panel.$('#save-result').textContent = 'Choose a disease first.'; return; }
    const patch = { body: this.bodies(concept), target: { state: { campaign: panel.$('#campaign').value.trim() } } };
    await panel.patchAndShow(id, etag, patch, kind, {
      saved: `Updated ${escapeHtml(panel.vocabulary.label(concept))}`,
      stale: 'Not saved: someone changed this annotation since you opened it. Open it again to see their version.',
      failed: 'Not saved',
      onSaved: () => this.close() });
  }
}
