//! The interface between the host and `shaders/modal_step.wgsl`, defined once.
//!
//! * `bindings!` lists the shader's bindings once: from that one list come the bind-group
//!   layout ([`layout_entries`]), the buffers of a dispatch by name ([`Bound`], whose
//!   [`Bound::entries`] puts each buffer at its binding) and the table the tests compare
//!   with the shader ([`BINDINGS`]).
//! * [`Params`] is the shader's uniform block, its fields listed once by `params!`
//!   (which also gives [`PARAMS_FIELDS`], their names, offsets and sizes).
//! * The coefficient count and order are [`crate::backend::coef`].
//!
//! The tests below parse the WGSL with naga and fail when the shader and this module
//! disagree: binding numbers, names, address spaces, access modes and element types; the
//! `Params` members' names, offsets and sizes; `NCOEF` and the `C_*` coefficient indices.

/// How the shader accesses a binding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Access {
    /// `var<uniform>`.
    Uniform,
    /// `var<storage, read>`.
    Read,
    /// `var<storage, read_write>`.
    ReadWrite,
}

/// What a binding holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Element {
    /// The [`Params`] block.
    Params,
    /// `array<real>`: the working precision.
    Real,
    /// `array<u32>`.
    U32,
    /// `array<atomic<u32>>`.
    AtomicU32,
}

/// One binding of group 0.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BindingDef {
    /// The `@binding` number.
    pub binding: u32,
    /// The shader's variable name (and the [`Bound`] field).
    pub name: &'static str,
    /// Address space and access mode.
    pub access: Access,
    /// What it holds.
    pub element: Element,
}

/// Declares the bindings once: [`BINDINGS`], [`Bound`] and [`Bound::entries`].
macro_rules! bindings {
    ($($(#[doc = $doc:literal])* $name:ident = $binding:literal: $access:ident $element:ident,)*) => {
        /// Every binding of the shader (group 0), in binding order.
        pub const BINDINGS: &[BindingDef] = &[$(BindingDef {
            binding: $binding,
            name: stringify!($name),
            access: Access::$access,
            element: Element::$element,
        },)*];

        /// The buffers of one dispatch, one field per binding, named as in the shader.
        pub struct Bound<'a> {
            $($(#[doc = $doc])* pub $name: &'a wgpu::Buffer,)*
        }

        impl<'a> Bound<'a> {
            /// The bind-group entries: each buffer, whole, at its binding.
            pub fn entries(&self) -> Vec<wgpu::BindGroupEntry<'a>> {
                vec![$(wgpu::BindGroupEntry {
                    binding: $binding,
                    resource: self.$name.as_entire_binding(),
                },)*]
            }
        }
    };
}

bindings! {
    /// The [`Params`] block.
    params = 0: Uniform Params,
    /// `[case][mode][NCOEF]`, [`crate::backend::coef`] order.
    coef = 1: Read Real,
    /// `[case][mode][q, q']`.
    state = 2: ReadWrite Real,
    /// `[case][steps + 1][n_inputs]`.
    inputs = 3: Read Real,
    /// `[case][steps][n_outputs]`.
    outputs = 4: ReadWrite Real,
    /// `[case?][n_inputs][n_modes]`.
    phi_in = 5: Read Real,
    /// `[case?][n_outputs][n_modes]`.
    phi_out = 6: Read Real,
    /// `[n_outputs]`: [`crate::backend::Quantity::code`].
    quantity = 7: Read U32,
    /// The fewest steps any case completed (the host sets it to `u32::MAX` first).
    done = 8: ReadWrite AtomicU32,
}

/// The bind-group layout entries of [`BINDINGS`] (all compute, no dynamic offsets).
pub fn layout_entries() -> Vec<wgpu::BindGroupLayoutEntry> {
    BINDINGS
        .iter()
        .map(|b| wgpu::BindGroupLayoutEntry {
            binding: b.binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: match b.access {
                    Access::Uniform => wgpu::BufferBindingType::Uniform,
                    Access::Read => wgpu::BufferBindingType::Storage { read_only: true },
                    Access::ReadWrite => wgpu::BufferBindingType::Storage { read_only: false },
                },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        })
        .collect()
}

/// Declares [`Params`] (all `u32` fields, `#[repr(C)]`) and [`PARAMS_FIELDS`] from one list.
macro_rules! params {
    ($($(#[doc = $doc:literal])* $name:ident,)*) => {
        /// The uniform block of the shader (`struct Params`).
        #[repr(C)]
        #[derive(Debug, Clone, Copy, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
        pub struct Params {
            $($(#[doc = $doc])* pub $name: u32,)*
        }

        /// `(name, byte offset, byte size)` of every [`Params`] field, in order.
        pub const PARAMS_FIELDS: &[(&str, usize, usize)] = &[$((
            stringify!($name),
            std::mem::offset_of!(Params, $name),
            std::mem::size_of::<u32>(),
        ),)*];
    };
}

params! {
    /// Cases in this dispatch.
    n_cases,
    /// Modes per case.
    n_modes,
    /// Input channels.
    n_inputs,
    /// Output rows.
    n_outputs,
    /// Steps in this dispatch; the inputs hold `steps + 1` samples per case.
    steps,
    /// Reals between the input shapes of consecutive cases (0: shared).
    phi_in_stride,
    /// Reals between the output shapes of consecutive cases (0: shared).
    phi_out_stride,
    /// Pads the block to 32 bytes.
    pad,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::backend::coef;
    use crate::backend::gpu::shader::MODAL_STEP_WGSL;
    use naga::{AddressSpace, Module, StorageAccess, TypeInner};

    fn module() -> Module {
        naga::front::wgsl::parse_str(MODAL_STEP_WGSL)
            .unwrap_or_else(|e| panic!("{}", e.emit_to_string(MODAL_STEP_WGSL)))
    }

    /// What the shader declares for a binding, in this module's terms.
    fn reflect(
        module: &Module,
        ty: naga::Handle<naga::Type>,
        space: AddressSpace,
    ) -> (Access, Element) {
        let access = match space {
            AddressSpace::Uniform => Access::Uniform,
            AddressSpace::Storage { access } if access == StorageAccess::LOAD => Access::Read,
            AddressSpace::Storage { access }
                if access == StorageAccess::LOAD | StorageAccess::STORE =>
            {
                Access::ReadWrite
            }
            other => panic!("unexpected address space {other:?}"),
        };
        let ty = &module.types[ty];
        let element = match &ty.inner {
            TypeInner::Struct { .. } if ty.name.as_deref() == Some("Params") => Element::Params,
            TypeInner::Array { base, .. } => match &module.types[*base].inner {
                // `real` is f32 as the file is written.
                TypeInner::Scalar(s) if *s == naga::Scalar::F32 => Element::Real,
                TypeInner::Scalar(s) if *s == naga::Scalar::U32 => Element::U32,
                TypeInner::Atomic(s) if *s == naga::Scalar::U32 => Element::AtomicU32,
                other => panic!("unexpected element type {other:?}"),
            },
            other => panic!("unexpected binding type {other:?}"),
        };
        (access, element)
    }

    #[test]
    fn the_shaders_bindings_are_the_contracts() {
        let module = module();
        let mut found: Vec<BindingDef> = module
            .global_variables
            .iter()
            .filter_map(|(_, v)| {
                let rb = v.binding.as_ref()?;
                assert_eq!(rb.group, 0, "{:?}", v.name);
                let (access, element) = reflect(&module, v.ty, v.space);
                Some(BindingDef {
                    binding: rb.binding,
                    name: v.name.clone().map(|n| &*n.leak()).unwrap_or(""),
                    access,
                    element,
                })
            })
            .collect();
        found.sort_by_key(|b| b.binding);
        assert_eq!(found, BINDINGS);
        // Numbered 0.. without gaps, as the layout and `Bound::entries` assume.
        for (i, b) in BINDINGS.iter().enumerate() {
            assert_eq!(b.binding as usize, i);
        }
        let layout = layout_entries();
        assert_eq!(layout.len(), BINDINGS.len());
        assert!(matches!(
            layout[0].ty,
            wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                ..
            }
        ));
    }

    #[test]
    fn params_has_the_shaders_members_offsets_and_sizes() {
        let module = module();
        let (_, ty) = module
            .types
            .iter()
            .find(|(_, t)| t.name.as_deref() == Some("Params"))
            .expect("struct Params in the shader");
        let TypeInner::Struct { members, span } = &ty.inner else {
            panic!("Params is not a struct");
        };
        let wgsl: Vec<(String, usize, usize)> = members
            .iter()
            .map(|m| {
                let size = module.types[m.ty].inner.size(module.to_ctx()) as usize;
                (m.name.clone().unwrap_or_default(), m.offset as usize, size)
            })
            .collect();
        let rust: Vec<(String, usize, usize)> = PARAMS_FIELDS
            .iter()
            .map(|(n, o, s)| (n.to_string(), *o, *s))
            .collect();
        assert_eq!(wgsl, rust);
        assert_eq!(*span as usize, std::mem::size_of::<Params>());
    }

    /// The value of the shader's `const name: u32`.
    fn constant(module: &Module, name: &str) -> u32 {
        let (_, c) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("no `const {name}` in the shader"));
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::U32(v)) => v,
            ref other => panic!("`const {name}` is {other:?}, not a u32 literal"),
        }
    }

    #[test]
    fn the_shaders_coefficient_count_and_indices_are_the_hosts() {
        let module = module();
        assert_eq!(constant(&module, "NCOEF") as usize, coef::COUNT);
        for (name, at) in coef::NAMES {
            assert_eq!(
                constant(&module, &format!("C_{name}")) as usize,
                at,
                "C_{name}"
            );
        }
        // And the shader indexes `coef` through those names only: no literal offsets left.
        for line in MODAL_STEP_WGSL.lines() {
            for rest in line.split("coef[b").skip(1) {
                assert!(rest.starts_with(" + C_"), "{line}");
            }
        }
    }
}
