import assert from 'node:assert/strict';
import { describe, test } from 'node:test';
import { Vector3 } from 'three';
import { CHANGE_COLOURS, changeColours } from '../src/atlas/statistics_section.js';
import { measureSummary } from '../src/drawing.js';
import { barChart } from '../src/statistics.js';

describe('campaign comparison colours', () => {
  test('new and resolved by their class, a continued one by its change and its earlier self grey', () => {
    const colours = changeColours({
      new: [{ id: 'n' }], resolved: [{ id: 'r' }], continued: [{ from: 'a', to: 'b', change: 'grown' }],
    });
    assert.deepEqual(Object.fromEntries(colours), {
      n: CHANGE_COLOURS.new, r: CHANGE_COLOURS.resolved, b: CHANGE_COLOURS.grown, a: CHANGE_COLOURS.unchanged,
    });
  });
});

describe('charts and the measuring readout', () => {
  test('bars scale to the largest value; no rows, no chart', () => {
    assert.equal(barChart('empty', []), '');
    const svg = barChart('count', [{ label: 'a', value: 2, text: '2', colour: '#f00' }, { label: 'b', value: 1, text: '1', colour: '#0f0' }]);
    const widths = [...svg.matchAll(/<rect [^>]*width="([\d.]+)"/g)].map((m) => Number(m[1]));
    assert.equal(widths.length, 2);
    assert.equal(widths[0], 2 * widths[1]);
  });

  test('the last segment, the polyline and first to last', () => {
    assert.equal(measureSummary([new Vector3()]), null);
    const summary = measureSummary([new Vector3(0, 0, 0), new Vector3(3, 0, 0), new Vector3(3, 4, 0)]);
    assert.deepEqual(summary, { segment: 4, along: 7, straight: 5, vertices: 3 });
  });
});
