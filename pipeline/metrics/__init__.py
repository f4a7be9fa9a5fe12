"""Pose, size and shape metrics, exact and symmetry-aware, in BOP's argument conventions.

``R`` ``(3, 3)``, ``t`` ``(3,)`` or ``(3, 1)``, points ``(n, 3)``, in the units given
(BOP files: mm; poseforge: metres). Symmetries: a poseforge label (``"y-cone"``), a BOP
``models_info`` entry, or transforms (list of ``(R, t)``, 4x4 matrices, or arrays).
``*_batch`` functions take stacked arrays and return one value per row.

==========================  ===================================================
``add``, ``adds``            ADD, ADD-S (KD-tree)                            
``mssd``, ``mspd``, ``vsd``  BOP19 errors                                    
``rotation_error``           symmetry-aware geodesic angle (deg)             
``translation_error``        Euclidean distance                              
``iou_3d``                   exact oriented-box IoU, symmetry-aware          
``chamfer``                  Chamfer distance (pytorch3d / FoundationPose)   
``symmetry_transforms``      BOP symmetry expansion (identity first)         
``auc``                      AUC up to 0.1 m (FoundationPose / VOC)          
``recalls``, ``average_recall``, ``ar_vsd``, ``ar_bop19``  BOP19 scores     
==========================  ===================================================
"""
from .iou import box_intersection_volume, iou_3d, iou_3d_batch, iou_3d_symmetric_batch
from .pose import (
    add,
    add_batch,
    adds,
    adds_batch,
    mspd,
    mspd_batch,
    mssd,
    mssd_batch,
    n_deg_m_cm,
    rotation_error,
    rotation_error_batch,
    transform_points,
    translation_error,
    translation_error_batch,
)
from .scores import (
    AUC_CONVENTIONS,
    DEFAULT_AUC,
    MSPD_THRESHOLDS,
    MSSD_THRESHOLDS,
    VSD_THRESHOLDS,
    accuracy_below,
    ar_bop19,
    ar_vsd,
    auc,
    average_recall,
    per_category_mean,
    recalls,
    success_rate,
)
from .shape import CHAMFER_CONVENTIONS, DEFAULT_CHAMFER, chamfer
from .symmetries import as_transforms, symmetry_transforms
from .vsd import VSD_DELTA_MM, VSD_TAUS, ModelRenderer, depth_to_distance, vsd, vsd_from_distances

__all__ = [
    "add", "add_batch", "adds", "adds_batch", "mssd", "mssd_batch", "mspd", "mspd_batch", "vsd",
    "vsd_from_distances", "depth_to_distance", "ModelRenderer", "rotation_error", "rotation_error_batch",
    "translation_error", "translation_error_batch", "n_deg_m_cm", "transform_points", "iou_3d", "iou_3d_batch",
    "iou_3d_symmetric_batch", "box_intersection_volume", "chamfer", "symmetry_transforms", "as_transforms",
    "auc", "recalls", "average_recall", "ar_vsd", "ar_bop19", "success_rate", "accuracy_below",
    "per_category_mean", "MSSD_THRESHOLDS", "MSPD_THRESHOLDS", "VSD_THRESHOLDS", "VSD_TAUS", "VSD_DELTA_MM",
    "AUC_CONVENTIONS", "DEFAULT_AUC", "CHAMFER_CONVENTIONS", "DEFAULT_CHAMFER",
]
