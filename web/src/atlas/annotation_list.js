// The tileset's annotations in the atlas: the filters (text, family, disease, severity, campaign,
// zone, creator, in view), the list, the selection's details, the hover tooltip and the flight to
// an annotation.
import { Box3, Vector3 } from 'three';
import { centroid, pointsFromSelector, ringNormal } from '../annotation_geometry.js';
import { escapeHtml } from '../vocabulary.js';
import { bodyOf, describeMeasurement } from './annotation_body.js';

// How often the "in view" filter looks whether the view box changed.
const IN_VIEW_POLL_MS = 600;
// Typing in a filter field queries once the typing pauses.
const FILTER_DEBOUNCE_MS = 250;

export const selectionHtml = () => `
      <section id="selection" hidden></section>`;

export const listHtml = (vocabulary) => `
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
      </section>`;

export class AnnotationList {
  constructor(panel) {
    this.panel = panel;
    this.entries = [];
    this.selected = null;
    this.queries = 0;
    const { element, canvas, tooltip, navigation, $ } = panel;

    let debounce = 0;
    const refilter = () => { clearTimeout(debounce); debounce = setTimeout(() => this.reload(), FILTER_DEBOUNCE_MS); };
    for (const input of element.querySelectorAll('.filters input')) input.addEventListener('input', refilter);
    for (const select of element.querySelectorAll('.filters select, .filters input[type=checkbox]')) {
      select.addEventListener('change', () => this.reload());
    }

    addEventListener('keydown', (event) => {
      if (event.code === 'Escape' && !event.defaultPrevented && !panel.tools.drawing.tool && !(event.target instanceof HTMLInputElement)) this.select(null);
    });
    // "In view" follows what the camera sees: a new query once the view box has changed, whether the
    // camera moved or finer tiles arrived (the box ends at the farthest surface seen, and surfaces
    // not loaded yet are seen through).
    let lastView = '';
    setInterval(() => {
      if (!$('#filter-in-view').checked) { lastView = ''; return; }
      if (navigation.flight) return;
      const view = this.viewBox();
      if (view !== lastView) { lastView = view; this.reload(); }
    }, IN_VIEW_POLL_MS);
    canvas.addEventListener('pointermove', (event) => this.hover(event));
    canvas.addEventListener('pointerleave', () => { tooltip.hidden = true; });
  }

  filters() {
    const { $ } = this.panel;
    return {
      q: $('#filter-q').value.trim(),
      family: $('#filter-family').value,
      concept: $('#filter-concept').value,
      severity: $('#filter-severity').value,
      campaign: $('#filter-campaign').value.trim(),
      zone: $('#filter-zone').value,
      creator: $('#filter-creator').value.trim(),
      bbox: $('#filter-in-view').checked ? this.viewBox() : '',
    };
  }

  // The box around what the camera sees: the frustum cut at the farthest surface seen on a 5×5 grid
  // of rays, within the site's bounds (a box, so it may hold a little more than the view).
  viewBox() {
    const { navigation, canvas, picker } = this.panel;
    const camera = navigation.camera;
    const rect = canvas.getBoundingClientRect();
    let far = 0;
    for (let i = 0; i < 5; i++) {
      for (let j = 0; j < 5; j++) {
        const hit = picker.pick(rect.left + ((i + 0.5) / 5) * rect.width, rect.top + ((j + 0.5) / 5) * rect.height);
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
    if (navigation.bounds) box.intersect(navigation.bounds);
    if (box.isEmpty()) box.set(camera.position, camera.position);
    return [...box.min.toArray(), ...box.max.toArray()].map((v) => v.toFixed(3)).join(',');
  }

  async reload() {
    const { client, vocabulary, layer, statistics, $ } = this.panel;
    const query = ++this.queries;   // only the latest query's answer is shown
    let items;
    try {
      items = await client.list(this.filters());
      if (query !== this.queries) return;
    } catch (error) {
      if (query !== this.queries) return;
      $('#list-count').textContent = '';
      $('#annotation-list').innerHTML = `<li class="readonly">${escapeHtml(error.message)}</li>`;
      return;
    }
    this.entries = items.map((annotation) => {
      const shape = pointsFromSelector(annotation.target && annotation.target.selector);
      const concept = bodyOf(annotation, 'classifying')?.source ?? '';
      return shape && {
        id: annotation.id, annotation, concept, family: vocabulary.familyOf(concept),
        severity: bodyOf(annotation, 'assessing')?.severity ?? null, ...shape,
      };
    }).filter(Boolean);
    layer.setAnnotations(this.entries);
    if (this.selected && !this.entries.some((e) => e.id === this.selected)) this.selected = null;
    layer.setSelected(this.selected);
    this.renderList();
    this.renderSelection();
    await statistics.show();
  }

  renderList() {
    const { vocabulary, layer, $ } = this.panel;
    $('#list-count').textContent = `(${this.entries.length})`;
    const list = $('#annotation-list');
    list.innerHTML = this.entries.map((entry) => `
      <li data-id="${escapeHtml(entry.id)}" class="${entry.id === this.selected ? 'selected' : ''}">
        <span class="swatch" style="background:${layer.colourOf(entry.family)}"></span>
        <span class="name">${escapeHtml(vocabulary.label(entry.concept))}</span>
        <span class="meta">${entry.severity ? `S${entry.severity} · ` : ''}${escapeHtml(entry.annotation.target.state?.campaign ?? '')}</span>
      </li>`).join('');
    for (const item of list.querySelectorAll('li[data-id]')) {
      item.addEventListener('click', () => { this.select(item.dataset.id); this.flyTo(item.dataset.id); });
    }
  }

  select(id) {
    this.selected = id;
    this.panel.layer.setSelected(id);
    for (const item of this.panel.element.querySelectorAll('#annotation-list li[data-id]')) item.classList.toggle('selected', item.dataset.id === id);
    this.renderSelection();
  }

  renderSelection() {
    const { vocabulary, access, form, shapes, $ } = this.panel;
    const section = $('#selection');
    const entry = this.entries.find((e) => e.id === this.selected);
    section.hidden = !entry;
    if (!entry) return;
    const a = entry.annotation;
    const description = bodyOf(a, 'describing')?.value;
    section.innerHTML = `<h3>Selected</h3><dl>
      <dt>disease</dt><dd>${escapeHtml(vocabulary.label(entry.concept))}</dd>
      <dt>family</dt><dd>${escapeHtml(vocabulary.label(entry.family ?? ''))}</dd>
      <dt>severity</dt><dd>${entry.severity ?? '–'}</dd>
      <dt>campaign</dt><dd>${escapeHtml(a.target.state?.campaign ?? '')}</dd>
      <dt>by</dt><dd>${escapeHtml(a.creator?.name ?? '')}, ${escapeHtml((a.created ?? '').slice(0, 10))}</dd>
      ${entry.kind !== 'point' ? `<dt>measured</dt><dd data-measured>${escapeHtml(describeMeasurement(a, entry.kind))}</dd>` : ''}
      ${description ? `<dt>note</dt><dd>${escapeHtml(description)}</dd>` : ''}</dl>
      ${access.mayChange(entry) ? `<div class="buttons"><button type="button" id="edit">Edit</button><button type="button" id="edit-vertices">Edit vertices</button>
        <button type="button" id="redraw">Redraw shape</button><button type="button" id="delete">Delete</button></div>` : ''}`;
    section.querySelector('#edit')?.addEventListener('click', () => form.startEdit());
    section.querySelector('#edit-vertices')?.addEventListener('click', () => shapes.startVertexEdit());
    section.querySelector('#redraw')?.addEventListener('click', () => shapes.startRedraw());
    section.querySelector('#delete')?.addEventListener('click', (event) => shapes.deleteSelected(event.currentTarget));
  }

  hover(event) {
    const { tools, shapes, layer, canvas, vocabulary, tooltip } = this.panel;
    if (event.buttons || tools.drawing.tool || shapes.vertices.active) { tooltip.hidden = true; return; }
    const entry = layer.hitTest(event.clientX, event.clientY, canvas);
    tooltip.hidden = !entry;
    if (!entry) return;
    tooltip.textContent = `${vocabulary.label(entry.concept)}${entry.severity ? ` · severity ${entry.severity}` : ''} · ${entry.annotation.target.state?.campaign ?? ''}`;
    tooltip.style.left = `${event.clientX + 14}px`;
    tooltip.style.top = `${event.clientY + 10}px`;
  }

  // Frames the annotation from the side its surface faces (toward the middle of the site).
  flyTo(id) {
    const { navigation } = this.panel;
    const entry = this.entries.find((e) => e.id === id);
    if (!entry) return;
    const target = centroid(entry.points);
    const size = Math.max(0.25, ...entry.points.map((p) => p.distanceTo(target)));
    const inside = navigation.bounds ? navigation.bounds.getCenter(new Vector3()).sub(target) : new Vector3();
    let direction = entry.kind === 'polygon' ? ringNormal(entry.points) : inside.clone();
    if (direction.lengthSq() === 0) direction = navigation.camera.position.clone().sub(target);
    direction.normalize();
    if (inside.lengthSq() > 0 && direction.dot(inside) < 0) direction.negate();
    const distance = Math.min(size * 3 + 0.5, inside.length() > 0.5 ? inside.length() * 0.9 : Infinity);
    navigation.flyTo(target, target.clone().addScaledVector(direction, distance));
  }
}
