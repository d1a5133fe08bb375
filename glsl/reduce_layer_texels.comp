#version 460
// STRATEGY_LAYER_TEXELS, pixel pass: layer-lanes' shape (one invocation per layer and band of
// rows, consecutive lanes on different layers, face runs along the rows; see
// reduce_layer_lanes.comp) with its loads made four pixels wide, its walk limited to the
// job's pixel box and four rows walked side by side. The ids are read as linear layers of rows
// through an RGBA32UI uniform texel buffer, one fetch four neighbouring pixels: on a CPU device
// the memory of the linear image the raster pass rendered into (rows as the driver pads them),
// elsewhere a copy of the layers (rows padded to a multiple of four pixels, `id_row_pixels` in
// src/abi.rs); pc.id_row_texels and pc.id_layer_texels say where rows and layers start. The
// pixel weights come four at a time the same way from a table padded like the copy. No other
// memory is read in the pixel loop. A band has at most LAYER_TEXEL_BAND_QUADS texels of a row
// each (llvmpipe's 65,535-iteration limit, see reduce_layer_lanes.comp): a whole layer up to
// 256².
//
// Why (measured on lavapipe, BENCHMARKS §2): llvmpipe gathers a texel fetch as one vector load
// per lane, so a fetch of four 32-bit channels costs about what a one-channel imageLoad does,
// with no 2-D bounds checks; a storage-buffer load (layer-lanes' weight per object pixel) is a
// scalar loop over the lanes. llvmpipe also runs both sides of every branch under a mask, so
// every pixel walked costs its whole step, and a finished run costs a locked 64-bit add in a
// loop over the lanes. Hence:
// - the pixel box (Job.pixel_box, the mesh's bounding box projected on the CPU): sampled
//   buildings cover a sixth of their layer, their boxes about half;
// - lanes take the layers in order of box area (Job.walk_layer), because a vector of lanes
//   walks as long as its largest box;
// - four rows at once, x by x, with the last finished run held back: the runs of one face in
//   neighbouring rows end one after another and merge into one tally update (on sampled
//   buildings a run is three pixels long, and the merges remove about 45 % of the updates);
// - each strip of four rows first finds the texels of the box where it or the row above has
//   an object pixel, a loop of fetches and ORs without a flush, and walks only those: a
//   third fewer pixels walked on sampled Petronas layers (30.8k a layer in the box, 19.6k).
//
// What it counts is what layer-lanes counts: per (job, face) pixels and solid-angle weight in
// the tallies (zeroed by a fill before this pass), per layer the object pixels, silhouette
// edges and bounding box. Padding pixels (x ≥ R) and pixels outside the box are background,
// which is what the image extended by background has there, so a row's last object pixel
// counts its pair on the right through them, or through the end-of-row term.
#extension GL_EXT_shader_atomic_int64 : require
#include "thumbgal.glsl"

layout(local_size_x = LAYER_LANES) in;

layout(std430, set = 0, binding = BINDING_JOBS) readonly buffer Jobs { Job jobs[]; };
layout(std430, set = 0, binding = BINDING_COUNTERS) buffer Counters { LayerCounters counters[]; };
layout(std430, set = 0, binding = BINDING_FACE_TALLIES) buffer FaceTallies { FaceTally tallies[]; };
layout(set = 0, binding = BINDING_ID_QUADS) uniform usamplerBuffer id_quads;
layout(set = 0, binding = BINDING_WEIGHT_QUADS) uniform usamplerBuffer weight_quads;
layout(push_constant) uniform Push { ReducePush pc; };

#include "layer_bands.glsl"

// Rows an invocation walks side by side, one step of x at a time: the same face's runs in
// neighbouring rows then end one after another and merge into one tally update.
#define WALK_ROWS 4

// The state of one row's walk.
struct RowWalk {
    uint left;        // id of the pixel on the left (0: background or outside)
    uint run_id;      // id of the current run (0: a background run, never flushed)
    uint run_count;
    uint run_weight;
    uint pixels;      // object pixels so far
};

// The last finished run, held back in case the next one to finish is the same face's.
struct PendingRun {
    uint id;          // 0: none
    uint count;
    uint weight;
};

// A run of face id `id` (not 0) has finished: merged into the pending run if that is the same
// face and the weight still fits 32 bits, else the pending run goes to its tally.
void finish_run(inout PendingRun p, uint id, uint count, uint weight, uint slot_base, bool in_batch) {
    uint merged = p.weight + weight;
    bool same = id == p.id && merged >= weight;
    if (!same && p.id != 0u && in_batch) {
        flush_run(slot_base + p.id, p.count, p.weight);
    }
    p.count = same ? p.count + count : count;
    p.weight = same ? merged : weight;
    p.id = id;
}

// All ones for the pixels of texel q (pixels 4q..4q+3) that lie in the image, zero for the
// row padding past R.
uvec4 in_image(uint q, uint r) {
    return uvec4(lessThan(uvec4(4u * q) + uvec4(0u, 1u, 2u, 3u), uvec4(r))) * 0xffffffffu;
}

// One pixel at column x of a row: its id, the id above it and its weight.
void step(inout RowWalk w, inout PendingRun p, inout uint edges, inout uint min_x, inout uint max_x,
          uint here, uint above, uint weight, uint x, uint slot_base, bool in_batch) {
    bool object = here != 0u;
    edges += uint(object != (w.left != 0u)) + uint(object != (above != 0u));
    bool change = here != w.run_id;
    if (change && w.run_id != 0u) {
        finish_run(p, w.run_id, w.run_count, w.run_weight, slot_base, in_batch);
    }
    // Background runs count too; they are never flushed.
    w.run_count = change ? 1u : w.run_count + 1u;
    w.run_weight = change ? weight : w.run_weight + weight;
    w.run_id = here;
    w.pixels += uint(object);
    min_x = min(min_x, object ? x : 0xffffffffu);
    max_x = max(max_x, object ? x : 0u);
    w.left = here;
}

void main() {
    // Lanes past the batch walk the last lane's layer too and write nothing: no early return,
    // so the loops stay uniform.
    bool in_batch = gl_GlobalInvocationID.x < pc.job_count;
    uint layer = jobs[min(gl_GlobalInvocationID.x, pc.job_count - 1u)].walk_layer;
    uint r = pc.resolution;
    uint quads = (r + 3u) / 4u;
    uint band_rows = max(1u, LAYER_TEXEL_BAND_QUADS / quads);
    Job job = jobs[layer];
    // Only the job's pixel box is walked: every pixel outside it is background, so the walk
    // starts each row with background on the left, its first row with background above, and
    // after its last row counts that row's object pixels as pairs with the background below.
    uint box_x0 = job.pixel_box[0] & 0xffffu, box_y0 = job.pixel_box[0] >> 16u;
    uint box_x1 = job.pixel_box[1] & 0xffffu, box_y1 = job.pixel_box[1] >> 16u;
    uint y0 = max(gl_WorkGroupID.y * band_rows, box_y0);
    uint y1 = min(gl_WorkGroupID.y * band_rows + band_rows, box_y1);
    uint q0 = box_x0 / 4u, q1 = (box_x1 + 3u) / 4u;
    // Rows of the ids are pc.id_row_texels texels apart (at least `quads`), those of the
    // weight table `quads`.
    int id_row = int(pc.id_row_texels);
    int layer_base = int(layer * pc.id_layer_texels);
    // Tally slot of face id `id` (face index + 1) of this job.
    uint slot_base = job.visible_base * 32u - 1u - job.face_offset;

    PendingRun pending = PendingRun(0u, 0u, 0u);
    uint pixels = 0u, edges = 0u;
    uint min_x = 0xffffffffu, min_y = 0xffffffffu, max_x = 0u, max_y = 0u;
    for (uint y = y0; y < y1; y += WALK_ROWS) {
        RowWalk w[WALK_ROWS];
        int row[WALK_ROWS];
        int weight_row[WALK_ROWS];
        // Rows past the band's last are background throughout, and nothing is counted above
        // them; they read the last row.
        uvec4 valid[WALK_ROWS];
        for (uint j = 0u; j < WALK_ROWS; ++j) {
            w[j] = RowWalk(0u, 0u, 0u, 0u, 0u);
            uint yj = min(y + j, y1 - 1u);
            row[j] = layer_base + int(yj) * id_row;
            weight_row[j] = int(yj * quads);
            valid[j] = uvec4(y + j < y1 ? 0xffffffffu : 0u);
        }
        // The box's first row has background above it: its "above" fetch reads the row itself
        // and is masked.
        int above_row = y == box_y0 ? row[0] : row[0] - id_row;
        uvec4 has_above = uvec4(y == box_y0 ? 0u : 0xffffffffu);
        // The texels [strip_q0, strip_q1) of the box that hold an object pixel in the strip's
        // rows or the row above: outside them all five rows are background, so no run, pixel or
        // pair is there to count (pairs with the row below are the next strip's "above").
        uint strip_q0 = q1, strip_q1 = q0;
        for (uint q = q0; q < q1; ++q) {
            uvec4 ids = texelFetch(id_quads, above_row + int(q)) & has_above;
            for (uint j = 0u; j < WALK_ROWS; ++j) {
                ids |= texelFetch(id_quads, row[j] + int(q)) & valid[j];
            }
            bool object = any(notEqual(ids & in_image(q, r), uvec4(0u)));
            strip_q0 = object ? min(strip_q0, q) : strip_q0;
            strip_q1 = object ? q + 1u : strip_q1;
        }
        for (uint q = strip_q0; q < strip_q1; ++q) {
            uint x = 4u * q;
            uvec4 inside = in_image(q, r);
            uvec4 here[WALK_ROWS];
            uvec4 above[WALK_ROWS];
            uvec4 weight[WALK_ROWS];
            above[0] = texelFetch(id_quads, above_row + int(q)) & inside & has_above;
            for (uint j = 0u; j < WALK_ROWS; ++j) {
                here[j] = texelFetch(id_quads, row[j] + int(q)) & inside & valid[j];
                weight[j] = texelFetch(weight_quads, weight_row[j] + int(q));
                if (j > 0u) {
                    above[j] = here[j - 1u] & valid[j];
                }
            }
            for (uint i = 0u; i < 4u; ++i) {
                for (uint j = 0u; j < WALK_ROWS; ++j) {
                    step(w[j], pending, edges, min_x, max_x, here[j][i], above[j][i], weight[j][i], x + i, slot_base, in_batch);
                }
            }
        }
        for (uint j = 0u; j < WALK_ROWS; ++j) {
            if (w[j].run_id != 0u) {
                finish_run(pending, w[j].run_id, w[j].run_count, w[j].run_weight, slot_base, in_batch);
            }
            // The row's last pixel and the background on its right; the box's last row and the
            // background below it.
            edges += uint(w[j].left != 0u) + (y + j == box_y1 - 1u ? w[j].pixels : 0u);
            if (w[j].pixels != 0u) {
                min_y = min(min_y, y + j);
                max_y = max(max_y, y + j);
            }
            pixels += w[j].pixels;
        }
    }
    if (pending.id != 0u && in_batch) {
        flush_run(slot_base + pending.id, pending.count, pending.weight);
    }
    if (in_batch) {
        add_band(layer, r, edges, pixels, min_x, min_y, max_x, max_y);
    }
}
