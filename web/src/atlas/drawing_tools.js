// The atlas's drawing and measuring tools: the tool buttons and hints, the measuring readout (the
// picked polyline here, the path along the full-resolution surface from the server), and where a
// finished drawing goes (the annotation form, or the redrawn shape of the selection).
import { formatMetres } from '../annotation_geometry.js';
import { DrawingTool, measureSummary } from '../drawing.js';

const TOOL_NAMES = { point: 'Point', line: 'Crack (polyline)', polygon: 'Area (polygon)', measure: 'Measure' };
const TOOL_HINTS = {
  point: 'Click the surface to place the point.',
  line: 'Click along the crack; Enter or double-click finishes, Backspace undoes, Esc cancels.',
  polygon: 'Click the outline of the area; Enter or double-click finishes, Backspace undoes, Esc cancels.',
  measure: 'Click two or more points on the surface; Enter finishes the polyline, Esc stops measuring.',
};

export const toolsHtml = () => `
      <section id="tools">
        <div class="buttons">${Object.entries(TOOL_NAMES).map(([tool, name]) => `<button type="button" data-tool="${tool}">${name}</button>`).join('')}</div>
        <div class="buttons"><button type="button" id="undo">Undo</button><button type="button" id="cancel">Cancel</button>
          <button type="button" id="finish">Finish</button></div>
        <div id="tool-hint" class="help"></div>
        <div id="measure-result"></div>
      </section>`;

export class DrawingTools {
  constructor(panel) {
    this.panel = panel;
    const { $, element, canvas, picker } = panel;
    this.drawing = new DrawingTool(canvas, picker, {
      onChange: (state) => this.drawingChanged(state),
      onFinish: (drawing) => this.drawingFinished(drawing),
      onClick: (x, y) => { if (!panel.shapes.vertices.active) panel.list.select(panel.layer.hitTest(x, y, canvas)?.id ?? null); },
    });
    for (const button of element.querySelectorAll('[data-tool]')) {
      // Blurred so that Enter (finish) does not press the tool button again.
      button.addEventListener('click', () => { button.blur(); this.startTool(button.dataset.tool); });
    }
    $('#undo').addEventListener('click', () => this.drawing.undo());
    $('#cancel').addEventListener('click', () => this.drawing.cancel());
    $('#finish').addEventListener('click', () => this.drawing.finish());
  }

  // Drawing needs a token that may create annotations; measuring does not.
  accessChanged(canEdit) {
    for (const button of this.panel.element.querySelectorAll('[data-tool]')) {
      const drawingTool = button.dataset.tool !== 'measure';
      button.disabled = drawingTool && !canEdit;
      button.title = button.disabled ? 'Sign in with a surveyor token to draw' : '';
    }
    if (!canEdit && this.drawing.tool && this.drawing.tool !== 'measure') this.drawing.cancel();
  }

  startTool(tool) {
    const { shapes, form, layer, $ } = this.panel;
    shapes.vertices.cancel();
    shapes.redrawing = null;
    form.close();
    layer.setMeasure([]);
    $('#measure-result').textContent = '';
    this.drawing.start(tool);
  }

  drawingChanged({ tool, points }) {
    const { shapes, navigation, layer, element, $ } = this.panel;
    if (!tool && shapes.redrawing && !this.drawing.finishing) shapes.redrawing = null;
    navigation.capturePointer = !tool;   // clicks place vertices instead of locking the mouse
    for (const button of element.querySelectorAll('[data-tool]')) button.classList.toggle('active', button.dataset.tool === tool);
    $('#undo').disabled = !tool || points.length === 0;
    $('#cancel').disabled = !tool;
    $('#finish').disabled = !this.drawing.canFinish() || tool === 'point';
    $('#tool-hint').textContent = tool ? `${TOOL_HINTS[tool]} ${points.length} vertices.` : '';
    if (tool === 'measure') {
      if (points.length) layer.setMeasure(points);
      this.showMeasure(points);
    } else {
      layer.setDraft(tool, points);
      if (!tool) layer.setMeasure([]);
    }
  }

  showMeasure(points) {
    const summary = measureSummary(points);
    if (!summary) return;
    this.panel.$('#measure-result').innerHTML = `<dl>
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
    this.panel.$('#measure-result').append(row);
    try {
      const d = await this.panel.client.distance(a, b);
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
    const { shapes, form } = this.panel;
    if (shapes.redrawing) { shapes.saveShape(points); return; }
    form.openNew(kind, points);
  }
}
