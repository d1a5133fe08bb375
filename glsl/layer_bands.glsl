// What the layer strategies (reduce_layer_lanes.comp, reduce_layer_texels.comp) add to memory:
// a finished face run to its tally, and one band's scalar counters to its layer's.
// Needs the FaceTallies (`tallies`) and Counters (`counters`) buffers declared before the
// include.
#ifndef LAYER_BANDS_GLSL
#define LAYER_BANDS_GLSL

// One finished horizontal run of `count` pixels of one face, `weight` their summed weights.
void flush_run(uint slot, uint count, uint weight) {
#ifdef PACKED_TALLIES
    atomicAdd(tallies[slot].weight, uint64_t(weight) | (uint64_t(count) << PACKED_TALLY_PIXEL_SHIFT));
#else
    atomicAdd(tallies[slot].pixels, count);
    atomicAdd(tallies[slot].weight, uint64_t(weight));
#endif
}

// One band's silhouette edges, object pixels and bounding box, added to its layer's counters
// at resolution r. A band without object pixels can still hold edges: its first row's pairs
// with the row above.
void add_band(uint layer, uint r, uint edges, uint pixels, uint min_x, uint min_y, uint max_x, uint max_y) {
    if (edges != 0u) {
        atomicAdd(counters[layer].silhouette_edges, edges);
    }
    if (pixels != 0u) {
        atomicAdd(counters[layer].object_pixels, pixels);
        atomicMax(counters[layer].r_minus_min_x, r - min_x);
        atomicMax(counters[layer].r_minus_min_y, r - min_y);
        atomicMax(counters[layer].max_x_plus1, max_x + 1u);
        atomicMax(counters[layer].max_y_plus1, max_y + 1u);
    }
}

#endif
