//! Segmentation masks: the pixels that show one object.

use mujoco::{Frame, GeomId, MISSING_DEPTH};

/// The pixels (indices `y · width + x`, in row order) whose segmentation is one of an
/// object's geoms.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ObjectMask {
    pub width: usize,
    pub height: usize,
    pub pixels: Vec<usize>,
}

impl ObjectMask {
    /// The pixels of `frame` that show any of `geoms`.
    pub fn of(frame: &Frame, geoms: &[GeomId]) -> ObjectMask {
        let ids: Vec<i32> = geoms.iter().map(|g| g.index() as i32).collect();
        let pixels = frame
            .segmentation
            .iter()
            .enumerate()
            .filter(|(_, s)| ids.contains(s))
            .map(|(i, _)| i)
            .collect();
        ObjectMask {
            width: frame.width,
            height: frame.height,
            pixels,
        }
    }

    pub fn is_empty(&self) -> bool {
        self.pixels.is_empty()
    }

    pub fn len(&self) -> usize {
        self.pixels.len()
    }

    /// `(x, y)` of each pixel.
    pub fn coords(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        self.pixels
            .iter()
            .map(|&i| (i % self.width, i / self.width))
    }

    /// The pixels outside the mask that are 4-neighbours of it (its outline's outside), in
    /// row order.
    pub fn outline(&self) -> Vec<usize> {
        let (w, h) = (self.width, self.height);
        let inside = |i: usize| self.pixels.binary_search(&i).is_ok();
        let mut out: Vec<usize> = self
            .coords()
            .flat_map(|(x, y)| {
                [
                    (x > 0).then(|| y * w + x - 1),
                    (x + 1 < w).then(|| y * w + x + 1),
                    (y > 0).then(|| (y - 1) * w + x),
                    (y + 1 < h).then(|| (y + 1) * w + x),
                ]
            })
            .flatten()
            .filter(|&j| !inside(j))
            .collect();
        out.sort_unstable();
        out.dedup();
        out
    }

    /// How many of the mask's pixels lie on the image's outermost rows or columns, or next
    /// (4-neighbour) to a pixel without a measurement ([`MISSING_DEPTH`], the border an image
    /// shift uncovers): where the object may continue outside what the image shows.
    pub fn cut_pixels(&self, frame: &Frame) -> usize {
        let (w, h) = (self.width, self.height);
        let uncovered = |x: usize, y: usize| frame.depth[y * w + x] == MISSING_DEPTH;
        self.coords()
            .filter(|&(x, y)| {
                x == 0
                    || y == 0
                    || x + 1 == w
                    || y + 1 == h
                    || uncovered(x - 1, y)
                    || uncovered(x + 1, y)
                    || uncovered(x, y - 1)
                    || uncovered(x, y + 1)
            })
            .count()
    }
}
