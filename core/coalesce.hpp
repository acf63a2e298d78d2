#pragma once
// Input coalescing: which queued commands a later one makes redundant, so that a mesh can apply
// a burst of a drag or a twist scrub as its last command alone (latest wins).

#include "commands.hpp"

namespace deformd {

/// True when applying `later` alone, in place of `earlier` followed by `later`, gives the same
/// mesh (MeshEditor::apply, on any state): both carry the same gesture id and are
/// - moves of the same control points in the same order, every one to an absolute position
///   ("to", not "by"): the poses are the same and the positions the same up to rounding (a move
///   adds the change of eq. (3) from the poses it replaces), or
/// - twists about the same axis with the same options except their angles (an angle scrub:
///   within a gesture a twist is absolute): the same positions exactly.
/// The history is the same too (one gesture entry). Anything else (rotate, scale, relative
/// moves, no gesture, undo, redo, reset) is never superseded.
bool supersedes(const Command& later, const Command& earlier);

}  // namespace deformd
