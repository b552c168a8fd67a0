// The drawing being inspected and edited (linesplat JSON v1, docs/format.md), its edits and
// their undo history. Edits change the JSON exactly as `--init` reads it back: deleting a
// stroke removes it, freezes set the stroke's `freeze` flags, a dragged control point moves
// in `beziers` and is added to `freeze.control_points`, and a width change scales the width
// polynomial.

export class Editor {
  constructor(drawing) {
    this.drawing = drawing;
    this.undoStack = [];
    this.redoStack = [];
  }

  stroke(id) {
    return this.drawing.strokes.find((s) => s.id === id) || null;
  }

  // Runs `change` on the drawing, keeping the state before it for undo.
  edit(change) {
    const before = structuredClone(this.drawing);
    if (change(this.drawing) === false) {
      return false;
    }
    this.undoStack.push(before);
    this.redoStack = [];
    return true;
  }

  undo() {
    if (this.undoStack.length === 0) {
      return false;
    }
    this.redoStack.push(this.drawing);
    this.drawing = this.undoStack.pop();
    return true;
  }

  redo() {
    if (this.redoStack.length === 0) {
      return false;
    }
    this.undoStack.push(this.drawing);
    this.drawing = this.redoStack.pop();
    return true;
  }

  deleteStroke(id) {
    return this.edit((d) => {
      const n = d.strokes.length;
      d.strokes = d.strokes.filter((s) => s.id !== id);
      return d.strokes.length < n;
    });
  }

  setFreeze(id, flag, on) {
    return this.edit((d) => {
      const s = d.strokes.find((t) => t.id === id);
      if (!s) {
        return false;
      }
      s.freeze = Object.assign(defaultFreeze(), s.freeze || {});
      s.freeze[flag] = on;
      return true;
    });
  }

  // Sets the stroke's mean full width to `w` px, keeping the shape of its profile.
  setWidth(id, w) {
    if (!(w > 0) || !Number.isFinite(w)) {
      return false;
    }
    return this.edit((d) => {
      const s = d.strokes.find((t) => t.id === id);
      if (!s) {
        return false;
      }
      const poly = Array.isArray(s.width_poly) && s.width_poly.length > 0 ? s.width_poly : [s.width];
      const scale = s.width > 0 ? w / s.width : 1;
      s.width_poly = poly.length === 1 ? [w] : poly.map((c) => c * scale);
      s.width = w;
      return true;
    });
  }

  // The stroke's 3n+1 control points.
  static points(s) {
    const pts = s.beziers.map((b) => b.slice(0, 3)).flat();
    pts.push(s.beziers[s.beziers.length - 1][3]);
    return pts;
  }

  // Moves control point `k` (index into the 3n+1 points) to (x, y) and freezes it there.
  // `record` false updates the point during a drag without a new undo step.
  movePoint(id, k, x, y, record) {
    const apply = (d) => {
      const s = d.strokes.find((t) => t.id === id);
      if (!s) {
        return false;
      }
      const n = s.beziers.length;
      if (k < 0 || k > 3 * n) {
        return false;
      }
      const seg = Math.min(Math.floor(k / 3), n - 1);
      const j = k - 3 * seg;
      s.beziers[seg][j] = [x, y];
      if (j === 0 && seg > 0) {
        s.beziers[seg - 1][3] = [x, y];
      }
      if (j === 3 && seg + 1 < n) {
        s.beziers[seg + 1][0] = [x, y];
      }
      // A closed stroke ends where it starts: its first and last points move together.
      if (s.closed && (k === 0 || k === 3 * n)) {
        s.beziers[0][0] = [x, y];
        s.beziers[n - 1][3] = [x, y];
      }
      s.freeze = Object.assign(defaultFreeze(), s.freeze || {});
      const cps = new Set(s.freeze.control_points || []);
      cps.add(k);
      s.freeze.control_points = [...cps].sort((a, b) => a - b);
      return true;
    };
    if (record) {
      return this.edit(apply);
    }
    return apply(this.drawing);
  }
}

export function defaultFreeze() {
  return { stroke: false, points: false, width: false, texture: false, control_points: [] };
}

// The SVG path data of a stroke's centerline.
export function pathData(s) {
  const f = (p) => `${p[0]} ${p[1]}`;
  let d = `M ${f(s.beziers[0][0])}`;
  for (const b of s.beziers) {
    d += ` C ${f(b[1])} ${f(b[2])} ${f(b[3])}`;
  }
  return s.closed ? `${d} Z` : d;
}

// Opacity of a stroke's texture: the mean of its cells' sigmoids.
export function meanOpacity(s) {
  const logits = (s.texture && s.texture.logits) || [6];
  const sig = (v) => 1 / (1 + Math.exp(-v));
  return logits.reduce((a, v) => a + sig(v), 0) / logits.length;
}
