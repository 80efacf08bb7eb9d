// The disease vocabulary from GET /api/vocabulary: bilingual labels and family grouping.
export class Vocabulary {
  constructor(json) {
    this.families = json.families || [];
    this.concepts = new Map((json.concepts || []).map((concept) => [concept.id, concept]));
  }

  label(id) {
    const concept = this.concepts.get(id);
    if (!concept) return id;
    const { zh, en } = concept.prefLabel || {};
    return [zh, en].filter(Boolean).join(' · ') || id;
  }

  familyOf(id) {
    const concept = this.concepts.get(id);
    return concept ? concept.family || (this.families.includes(id) ? id : null) : null;
  }

  // [{ family, label, concepts: [concept] }] in the vocabulary's family order, then the rest.
  grouped() {
    const groups = new Map(this.families.map((family) => [family, { family, label: this.label(family), concepts: [] }]));
    const other = { family: '', label: 'other', concepts: [] };
    for (const concept of this.concepts.values()) (groups.get(this.familyOf(concept.id)) || other).concepts.push(concept);
    const list = [...groups.values()];
    if (other.concepts.length) list.push(other);
    for (const group of list) group.concepts.sort((a, b) => (a.id === group.family ? -1 : b.id === group.family ? 1 : a.id.localeCompare(b.id)));
    return list;
  }

  // <optgroup>s of <option value=id>, optionally only the concepts matching `search`.
  optionsHtml(search = '') {
    const needle = search.trim().toLowerCase();
    return this.grouped().map((group) => {
      const options = group.concepts
        .filter((c) => !needle || `${c.id} ${Object.values(c.prefLabel || {}).join(' ')}`.toLowerCase().includes(needle))
        .map((c) => `<option value="${escapeHtml(c.id)}">${escapeHtml(this.label(c.id))}</option>`).join('');
      return options ? `<optgroup label="${escapeHtml(group.label)}">${options}</optgroup>` : '';
    }).join('');
  }
}

export function escapeHtml(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
}
