// The deterioration atlas panel: its sections — access, drawing and measuring tools, the annotation
// form, shape editing, the filtered list with the selection, statistics and campaign comparison —
// each a module of its own, over the markup and the parts they share (client, vocabulary, layer).
import { escapeHtml } from '../vocabulary.js';
import { Access, accessHtml } from './access.js';
import { AnnotationForm, formHtml } from './annotation_form.js';
import { AnnotationList, listHtml, selectionHtml } from './annotation_list.js';
import { DrawingTools, toolsHtml } from './drawing_tools.js';
import { ShapeEditing, vertexEditHtml } from './shape_editing.js';
import { StatisticsSection, statisticsSectionHtml } from './statistics_section.js';
import { describeMeasurement } from './annotation_body.js';

const legendHtml = (vocabulary, layer) => `
      <section id="legend"><h3>Legend</h3>${vocabulary.families.map((family) => `
        <div class="legend-item"><span class="swatch" style="background:${layer.colourOf(family)}"></span>${escapeHtml(vocabulary.label(family))}</div>`).join('')}
      </section>`;

export class AtlasPanel {
  constructor(element, { client, vocabulary, layer, picker, navigation, canvas, tooltip }) {
    Object.assign(this, { element, client, vocabulary, layer, picker, navigation, canvas, tooltip });
    layer.setFamilies(vocabulary.families);
    element.innerHTML = `
      <h2>Deterioration atlas</h2>${accessHtml()}${toolsHtml()}${formHtml(vocabulary)}
      <div id="save-result"></div>${selectionHtml()}${vertexEditHtml()}${legendHtml(vocabulary, layer)}${listHtml(vocabulary)}${statisticsSectionHtml()}`;
    this.$ = (selector) => element.querySelector(selector);

    this.access = new Access(this);
    // The drawing tool's and the vertex editor's key and pointer handlers are registered before the
    // list's, which deselects on Escape and hovers only when neither is busy.
    this.tools = new DrawingTools(this);
    this.shapes = new ShapeEditing(this);
    this.form = new AnnotationForm(this);
    this.list = new AnnotationList(this);
    this.statistics = new StatisticsSection(this);

    this.showAccess();
    this.tools.drawingChanged({ tool: null, points: [] });
  }

  get entries() { return this.list.entries; }
  get vertices() { return this.shapes.vertices; }
  get drawing() { return this.tools.drawing; }

  identify() { return this.access.identify(); }
  showAccess(problem = '') { this.access.show(problem); }
  reload() { return this.list.reload(); }

  // What the token may do changed: the tools, an edit in progress and the selection's buttons follow.
  accessChanged() {
    this.tools.accessChanged(this.access.canEdit);
    this.shapes.accessChanged();
    this.list.renderSelection();
  }

  // The selected entry and its current version from the server ({ entry, fresh }), or null
  // (nothing selected, or the server's error shown).
  async fetchSelected() {
    const entry = this.list.entries.find((e) => e.id === this.list.selected);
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
      await this.list.reload();
      this.list.select(json.id);
      return json;
    } catch (error) {
      this.$('#save-result').className = 'readonly';
      this.$('#save-result').textContent = error.status === 412 ? stale : `${failed}: ${error.message}`;
      if (error.status === 403) this.access.refusedWrite();
      return null;
    }
  }
}
