// The atlas's statistics section: the server's charts for the current filters, the zone filter's
// choices, and the comparison of two campaigns (new / grown / shrunk / unchanged / resolved),
// optionally coloured in 3D.
import { formatMetres, formatSquareMetres } from '../annotation_geometry.js';
import { statisticsHtml } from '../statistics.js';
import { escapeHtml } from '../vocabulary.js';

// Campaign comparison classes (the annotation of the later campaign; earlier ones grey).
export const CHANGE_COLOURS = { new: '#ff3b30', grown: '#ff9500', shrunk: '#34c759', unchanged: '#8e8e93', resolved: '#0a84ff' };

export const statisticsSectionHtml = () => `
      <details id="statistics"><summary>Statistics</summary><div id="charts"></div>
        <h3>Compare campaigns</h3>
        <div class="filters"><select id="compare-from"></select><select id="compare-to"></select></div>
        <div class="buttons"><button type="button" id="compare">Compare</button></div>
        <label class="check"><input id="compare-colour" type="checkbox"> colour the annotations by change</label>
        <div id="comparison"></div>
      </details>`;

// Colours by annotation id: each comparison class's colour, the earlier side of a continued one grey.
export function changeColours(comparison) {
  const colours = new Map();
  for (const item of comparison.new) colours.set(item.id, CHANGE_COLOURS.new);
  for (const item of comparison.resolved) colours.set(item.id, CHANGE_COLOURS.resolved);
  for (const item of comparison.continued) {
    colours.set(item.to, CHANGE_COLOURS[item.change]);
    colours.set(item.from, CHANGE_COLOURS.unchanged);
  }
  return colours;
}

export class StatisticsSection {
  constructor(panel) {
    this.panel = panel;
    this.comparison = null;
    this.zones = new Set();   // every zone the server has grouped by so far
    panel.$('#compare').addEventListener('click', () => this.compare());
    panel.$('#compare-colour').addEventListener('change', () => this.colourByChange());
  }

  async compare() {
    const { client, $ } = this.panel;
    const from = $('#compare-from').value, to = $('#compare-to').value;
    const out = $('#comparison');
    if (!from || !to || from === to) { out.textContent = 'Choose two different campaigns.'; return; }
    try {
      this.comparison = await client.compare(from, to);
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
    const { layer, $ } = this.panel;
    if (!$('#compare-colour').checked || !this.comparison) { layer.setColourOverride(null); return; }
    layer.setColourOverride(changeColours(this.comparison));
  }

  async show() {
    const { client, list, vocabulary, layer, $ } = this.panel;
    try {
      const stats = await client.statistics(list.filters());
      const campaigns = stats.byCampaign.map((g) => g.campaign).filter(Boolean);
      for (const [id, pick] of [['#compare-from', 0], ['#compare-to', campaigns.length - 1]]) {
        const select = $(id);
        const chosen = select.value;
        select.innerHTML = campaigns.map((c) => `<option>${escapeHtml(c)}</option>`).join('');
        select.value = campaigns.includes(chosen) ? chosen : campaigns[Math.max(pick, 0)] ?? '';
      }
      // The zones the server groups by become the zone filter's choices (shown once there are any).
      for (const g of stats.byZone ?? []) if (g.zone) this.zones.add(g.zone);
      const zoneFilter = $('#filter-zone');
      if (this.zones.size > zoneFilter.options.length - 1) {
        const chosen = zoneFilter.value;
        zoneFilter.innerHTML = `<option value="">any zone</option>${[...this.zones].sort().map((z) => `<option>${escapeHtml(z)}</option>`).join('')}`;
        zoneFilter.value = chosen;
      }
      zoneFilter.hidden = this.zones.size === 0;
      $('#charts').innerHTML = statisticsHtml(stats, vocabulary, (family) => layer.colourOf(family));
    } catch (error) {
      $('#charts').textContent = error.message;
    }
  }
}
