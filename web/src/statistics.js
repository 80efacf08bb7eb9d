// Bar charts (plain SVG) of the server's atlas statistics: counts and areas by concept, family, zone
// (where the server groups by zone) and campaign.
import { formatSquareMetres } from './annotation_geometry.js';
import { escapeHtml } from './vocabulary.js';

const ROW = 16;
const LABEL_WIDTH = 110;
const BAR_WIDTH = 120;

// rows: [{ label, value, text, colour }]
export function barChart(title, rows) {
  if (rows.length === 0) return '';
  const max = Math.max(...rows.map((r) => r.value), 1e-12);
  const height = rows.length * ROW + 4;
  const bars = rows.map((row, i) => {
    const y = i * ROW + 2;
    const width = Math.max(1, (row.value / max) * BAR_WIDTH);
    return `<g><title>${escapeHtml(row.label)}: ${escapeHtml(row.text)}</title>
      <text x="${LABEL_WIDTH - 4}" y="${y + 11}" text-anchor="end">${escapeHtml(truncate(row.label, 18))}</text>
      <rect x="${LABEL_WIDTH}" y="${y + 2}" width="${width.toFixed(1)}" height="${ROW - 5}" fill="${row.colour}"></rect>
      <text x="${LABEL_WIDTH + width + 4}" y="${y + 11}">${escapeHtml(row.text)}</text></g>`;
  }).join('');
  return `<figure class="chart"><figcaption>${escapeHtml(title)}</figcaption>
    <svg viewBox="0 0 ${LABEL_WIDTH + BAR_WIDTH + 60} ${height}" width="100%" role="img" aria-label="${escapeHtml(title)}">${bars}</svg></figure>`;
}

function truncate(text, n) { return text.length > n ? `${text.slice(0, n - 1)}…` : text; }

// stats: GET /api/tilesets/{t}/statistics; vocabulary and colourOf(family) label and colour the bars.
export function statisticsHtml(stats, vocabulary, colourOf) {
  const name = (id) => (id ? vocabulary.label(id) : '(none)');
  const labelOf = (g, key) => (key === 'campaign' || key === 'zone' ? g[key] ?? '(none)' : name(g[key]));
  const counts = (groups, key, colour) => groups.map((g) => ({ label: labelOf(g, key), value: g.count, text: String(g.count), colour: colour(g) }));
  const areas = (groups, key, colour) => groups.filter((g) => g.area > 0)
    .map((g) => ({ label: labelOf(g, key), value: g.area, text: formatSquareMetres(g.area), colour: colour(g) }));
  const zones = Array.isArray(stats.byZone) ? stats.byZone : [];
  const byFamily = (g) => colourOf(g.family);
  const byConcept = (g) => colourOf(vocabulary.familyOf(g.concept));
  const neutral = () => '#8aa';
  return `<div class="help">${stats.total.count} annotations, ${formatSquareMetres(stats.total.area)} mapped</div>
    ${barChart('count by family', counts(stats.byFamily, 'family', byFamily))}
    ${barChart('area by family', areas(stats.byFamily, 'family', byFamily))}
    ${barChart('count by disease', counts(stats.byConcept, 'concept', byConcept))}
    ${barChart('area by disease', areas(stats.byConcept, 'concept', byConcept))}
    ${barChart('count by zone', counts(zones, 'zone', () => '#c9a46a'))}
    ${barChart('area by zone', areas(zones, 'zone', () => '#c9a46a'))}
    ${barChart('count by campaign', counts(stats.byCampaign, 'campaign', neutral))}
    ${barChart('area by campaign', areas(stats.byCampaign, 'campaign', neutral))}`;
}
