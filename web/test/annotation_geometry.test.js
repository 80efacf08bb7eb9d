import assert from 'node:assert/strict';
import { describe, test } from 'node:test';
import { Vector3 } from 'three';
import {
  centroid, formatMetres, formatSquareMetres, pointsFromSelector, polylineLength, ringNormal, selectorFromPoints, triangulateRing,
} from '../src/annotation_geometry.js';

const v = (x, y, z) => new Vector3(x, y, z);
const square = [v(0, 0, 1), v(2, 0, 1), v(2, 2, 1), v(0, 2, 1)];

describe('selectors', () => {
  test('a polygon goes out as a closed POLYGON Z ring and comes back without the closing vertex', () => {
    const selector = selectorFromPoints('polygon', square);
    assert.deepEqual(selector, { type: 'WktSelector', value: 'POLYGON Z ((0 0 1, 2 0 1, 2 2 1, 0 2 1, 0 0 1))' });
    const back = pointsFromSelector(selector);
    assert.equal(back.kind, 'polygon');
    assert.deepEqual(back.points.map((p) => p.toArray()), square.map((p) => p.toArray()));
  });

  test('lines and points round-trip; coordinates are rounded to 0.1 mm', () => {
    const line = selectorFromPoints('line', [v(0.123456, 1, 2), v(3, 4, 5)]);
    assert.equal(line.value, 'LINESTRING Z (0.1235 1 2, 3 4 5)');
    assert.equal(pointsFromSelector(line).kind, 'line');
    const point = selectorFromPoints('point', [v(1.00004, 2, 3)]);
    assert.deepEqual(point, { type: 'PointSelector', x: 1, y: 2, z: 3 });
    assert.deepEqual(pointsFromSelector(point).points[0].toArray(), [1, 2, 3]);
  });

  test('selectors the viewer cannot draw give null', () => {
    assert.equal(pointsFromSelector(null), null);
    assert.equal(pointsFromSelector({ type: 'FragmentSelector', value: 'xywh=1,2,3,4' }), null);
    assert.equal(pointsFromSelector({ type: 'WktSelector', value: 'POINT Z (1 2 3)' }), null);
    assert.equal(pointsFromSelector({ type: 'WktSelector', value: 'LINESTRING Z (1 2 x, 3 4 5)' }), null);
  });
});

describe('measures on picked vertices', () => {
  test('length, closed or open, centroid and Newell normal', () => {
    assert.equal(polylineLength(square), 6);
    assert.equal(polylineLength(square, true), 8);
    assert.deepEqual(centroid(square).toArray(), [1, 1, 1]);
    assert.deepEqual(ringNormal(square).toArray(), [0, 0, 1]);
    assert.equal(ringNormal([v(0, 0, 0), v(1, 0, 0)]).lengthSq(), 0);
  });

  test('a ring triangulates into n - 2 triangles, a degenerate one into none', () => {
    assert.equal(triangulateRing(square).length, 2 * 3);
    assert.deepEqual(triangulateRing([v(0, 0, 0), v(1, 1, 1), v(2, 2, 2)]), []);
  });

  test('formats centimetres below a metre and square centimetres below 0.01 m²', () => {
    assert.equal(formatMetres(0.0123), '1.2 cm');
    assert.equal(formatMetres(2.5), '2.500 m');
    assert.equal(formatMetres(12.345), '12.35 m');
    assert.equal(formatMetres(NaN), '–');
    assert.equal(formatSquareMetres(0.0025), '25.0 cm²');
    assert.equal(formatSquareMetres(1.5), '1.5000 m²');
  });
});
