import assert from 'node:assert/strict';
import { describe, test } from 'node:test';
import { escapeHtml, Vocabulary } from '../src/vocabulary.js';

const vocabulary = new Vocabulary({
  families: ['crack'],
  concepts: [
    { id: 'fissure', family: 'crack', prefLabel: { zh: '裂隙', en: 'Fissure' } },
    { id: 'crack', prefLabel: { en: 'Crack & deformation' } },
    { id: 'graffiti', prefLabel: { en: 'Graffiti <old>' } },
  ],
});

describe('Vocabulary', () => {
  test('labels are bilingual, falling back to the id', () => {
    assert.equal(vocabulary.label('fissure'), '裂隙 · Fissure');
    assert.equal(vocabulary.label('unknown'), 'unknown');
  });

  test('a concept\'s family is its own or itself when it names one', () => {
    assert.equal(vocabulary.familyOf('fissure'), 'crack');
    assert.equal(vocabulary.familyOf('crack'), 'crack');
    assert.equal(vocabulary.familyOf('graffiti'), null);
  });

  test('groups list the family concept first, then the rest under "other"', () => {
    const groups = vocabulary.grouped();
    assert.deepEqual(groups.map((g) => [g.family, g.concepts.map((c) => c.id)]), [['crack', ['crack', 'fissure']], ['', ['graffiti']]]);
  });

  test('options filter by any label and escape HTML', () => {
    assert.match(vocabulary.optionsHtml('裂'), /value="fissure"/);
    assert.doesNotMatch(vocabulary.optionsHtml('裂'), /graffiti/);
    assert.match(vocabulary.optionsHtml('graffiti'), /Graffiti &lt;old&gt;/);
    assert.equal(vocabulary.optionsHtml('nothing matches'), '');
    assert.equal(escapeHtml(`<a href="x">'&'</a>`), '&lt;a href=&quot;x&quot;&gt;&#39;&amp;&#39;&lt;/a&gt;');
  });
});
