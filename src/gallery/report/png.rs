//! The PNG outputs: gallery.png (the ring around the default) and clusters.png (one row per
//! cluster), and the PNG encoding every image of the report goes through.

use super::*;

pub(super) const WHITE: Rgba<u8> = Rgba([255, 255, 255, 255]);
pub(super) const RING_GREY: [u8; 3] = [205, 205, 205];

// ------------------------------------------------------------------------------------------
// PNG images

pub(super) fn encode_png(
    raw: &[u8],
    width: u32,
    height: u32,
    colour: ExtendedColorType,
    path: &Path,
) -> Result<Vec<u8>, ReportError> {
    let mut bytes = Vec::new();
    PngEncoder::new(&mut bytes)
        .write_image(raw, width, height, colour)
        .map_err(|source| ReportError::Png { path: path.to_path_buf(), source })?;
    Ok(bytes)
}

/// Opaque RGB: both canvases are on white, so an alpha channel would only add bytes.
pub(super) fn encode_canvas(canvas: RgbaImage, path: &Path) -> Result<Vec<u8>, ReportError> {
    let rgb = DynamicImage::ImageRgba8(canvas).into_rgb8();
    encode_png(rgb.as_raw(), rgb.width(), rgb.height(), ExtendedColorType::Rgb8, path)
}

/// Draws `thumbnail` into `rect`, resized when its size differs, blended over what is there.
pub(super) fn place(canvas: &mut RgbaImage, thumbnail: &RgbaImage, rect: Rect) {
    if rect.width == 0 || rect.height == 0 {
        return;
    }
    let fitted = if thumbnail.dimensions() == (rect.width, rect.height) {
        Cow::Borrowed(thumbnail)
    } else {
        Cow::Owned(imageops::resize(thumbnail, rect.width, rect.height, imageops::FilterType::Triangle))
    };
    imageops::overlay(canvas, fitted.as_ref(), i64::from(rect.x), i64::from(rect.y));
}

/// An anti-aliased circle line about two pixels wide.
pub(super) fn draw_circle(canvas: &mut RgbaImage, centre: [f64; 2], radius: f64, colour: [u8; 3]) {
    let (w, h) = canvas.dimensions();
    let lo = |c: f64| (c - radius - 2.0).floor().max(0.0) as u32;
    let (x0, y0) = (lo(centre[0]), lo(centre[1]));
    let x1 = ((centre[0] + radius + 2.0).ceil() as u32).min(w);
    let y1 = ((centre[1] + radius + 2.0).ceil() as u32).min(h);
    for y in y0..y1 {
        for x in x0..x1 {
            let d = (f64::from(x) + 0.5 - centre[0]).hypot(f64::from(y) + 0.5 - centre[1]);
            let coverage = (1.0 - (d - radius).abs()).clamp(0.0, 1.0);
            if coverage > 0.0 {
                let p = canvas.get_pixel_mut(x, y);
                for (channel, c) in p.0.iter_mut().zip(colour) {
                    *channel = (f64::from(*channel) * (1.0 - coverage) + f64::from(c) * coverage).round() as u8;
                }
            }
        }
    }
}

pub(super) fn fill_rect(canvas: &mut RgbaImage, rect: Rect, colour: [u8; 3]) {
    let (w, h) = canvas.dimensions();
    for y in rect.y..(rect.y + rect.height).min(h) {
        for x in rect.x..(rect.x + rect.width).min(w) {
            canvas.put_pixel(x, y, Rgba([colour[0], colour[1], colour[2], 255]));
        }
    }
}

/// Fig. 6: the default model in the centre, the representatives on the ring around it.
pub(super) fn gallery_image(data: &GalleryData, path: &Path) -> Result<RgbaImage, ReportError> {
    let layout = &data.layout;
    let ring = &data.thumbnails.ring;
    if ring.len() != layout.ring.len() {
        return Err(inconsistent(path, format!("{} ring thumbnails for {} ring slots", ring.len(), layout.ring.len())));
    }
    let mut canvas = RgbaImage::from_pixel(layout.width.max(1), layout.height.max(1), WHITE);
    if !layout.ring.is_empty() {
        let centre = [f64::from(layout.width) / 2.0, f64::from(layout.height) / 2.0];
        draw_circle(&mut canvas, centre, layout.radius, RING_GREY);
    }
    place(&mut canvas, &data.thumbnails.center.image, layout.center);
    for (slot, thumbnail) in layout.ring.iter().zip(ring) {
        place(&mut canvas, &thumbnail.image, slot.rect);
    }
    Ok(canvas)
}

/// Side of a clusters.png cell when no cluster row has a thumbnail to take the size from.
pub(super) const EMPTY_CELL: u32 = 32;

/// Fig. 5 left: one row per cluster, largest first; a bar as long as the cluster is large,
/// then its members nearest the centre first.
pub(super) fn clusters_image(data: &GalleryData, path: &Path) -> Result<RgbaImage, ReportError> {
    let rows = &data.thumbnails.cluster_rows;
    let sizes = &data.clustering.sizes;
    if rows.len() > sizes.len() {
        return Err(inconsistent(path, format!("{} thumbnail rows for {} clusters", rows.len(), sizes.len())));
    }
    let thumbnails = rows.iter().flatten();
    let cell_w = thumbnails.clone().map(|t| t.image.width()).max().unwrap_or(EMPTY_CELL).max(1);
    let cell_h = thumbnails.map(|t| t.image.height()).max().unwrap_or(EMPTY_CELL).max(1);
    let gap = (cell_w.min(cell_h) / 8).max(2);
    let bar_max = 2 * cell_w;
    let columns = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let width = gap + bar_max + gap + columns * (cell_w + gap);
    let height = gap + sizes.len() as u32 * (cell_h + gap);
    let mut canvas = RgbaImage::from_pixel(width, height, WHITE);

    let largest = sizes.iter().copied().max().unwrap_or(1).max(1);
    let bar_h = (cell_h / 4).max(2);
    for (cluster, &size) in sizes.iter().enumerate() {
        let top = gap + cluster as u32 * (cell_h + gap);
        let bar_w = ((f64::from(bar_max) * size as f64 / largest as f64).round() as u32).clamp(1, bar_max);
        let bar = Rect { x: gap, y: top + (cell_h - bar_h) / 2, width: bar_w, height: bar_h };
        fill_rect(&mut canvas, bar, cluster_colour(cluster));
        for (column, thumbnail) in rows.get(cluster).into_iter().flatten().enumerate() {
            let x = 2 * gap + bar_max + column as u32 * (cell_w + gap);
            place(&mut canvas, &thumbnail.image, Rect { x, y: top, width: cell_w, height: cell_h });
        }
    }
    Ok(canvas)
}

// ------------------------------------------------------------------------------------------
// SVG figures
