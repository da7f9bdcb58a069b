<?xml version="1.0"?>
<!--
  ServerManager configuration of the ModalMorph ParaView plugin, written by hand.
  Both proxies are Python algorithms (modalmorph.frontends.filters) created by vtkSIPythonSourceProxy;
  every property calls the algorithm's Set<Name> method. Property defaults must equal the
  engine's (modalmorph.options.DEFAULTS): tests/test_filters_vtk.py checks them, the
  enumerations and the documentation. The value standing for the engine's None ("automatic",
  "from the preset") is listed in modalmorph.frontends.filters.PROPERTIES.
-->
<ServerManagerConfiguration>
  <ProxyGroup name="filters">

    <SourceProxy name="ModalMatchFilter" label="Modal Match Filter"
                 class="modalmorph.frontends.filters.ModalMatchFilter" si_class="vtkSIPythonSourceProxy">
      <Documentation short_help="Match the nodes of two shapes by their FEM modes."
                     long_help="Modal matching of a source and a target contour or surface.">
        Builds a finite-element model of each shape (Sclaroff's Gaussian element or linear axial
        elements), computes its vibration modes and matches each source node to the target node
        whose low-order modal displacements are closest. Output 0 (Matched Source) is the source
        with point arrays MatchedTarget (index of the matched target point, -1 when unmatched)
        and MatchAffinity (dimensionless, 0 is a perfect match). Output 1 (Match Lines) holds one
        line per matched pair, from the source point to its target point, to show over both
        shapes. Bad input (empty, NaN points, too few points, duplicates) is reported in the
        output window and leaves the outputs empty.
      </Documentation>

      <InputProperty name="Source" port_index="0" command="SetInputConnection">
        <ProxyGroupDomain name="groups">
          <Group name="sources"/>
          <Group name="filters"/>
        </ProxyGroupDomain>
        <DataTypeDomain name="input_type">
          <DataType value="vtkPolyData"/>
        </DataTypeDomain>
        <Documentation>
          The shape to match: a 2D contour (polylines, constant z) or a 3D triangulated surface.
        </Documentation>
      </InputProperty>

      <InputProperty name="Target" port_index="1" command="SetInputConnection">
        <ProxyGroupDomain name="groups">
          <Group name="sources"/>
          <Group name="filters"/>
        </ProxyGroupDomain>
        <DataTypeDomain name="input_type">
          <DataType value="vtkPolyData"/>
        </DataTypeDomain>
        <Documentation>
          The shape matched to: same dimension and length unit as the source; the node count may
          differ.
        </Documentation>
      </InputProperty>

      <StringVectorProperty name="Element" command="SetElement" number_of_elements="1"
                            default_values="sclaroff">
        <StringListDomain name="list">
          <String value="sclaroff"/>
          <String value="axial"/>
        </StringListDomain>
        <Documentation>
          Finite element: sclaroff (Sclaroff's isoparametric Gaussian element, one element over
          the whole shape) or axial (grouped linear bar elements along the edges).
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="Sigma" command="SetSigma" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Gaussian width of the Sclaroff element, in the input's length unit; 0 = automatic
          (Sigma Factor times the mean nearest-neighbour spacing).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="SigmaFactor" command="SetSigmaFactor" number_of_elements="1"
                            default_values="3.0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0.01" max="20"/>
        <Documentation>
          Automatic sigma over the mean nearest-neighbour spacing, dimensionless, in (0, 20].
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Material" command="SetMaterial" number_of_elements="1"
                            default_values="polyethylene">
        <StringListDomain name="list">
          <String value="polyethylene"/>
          <String value="soft-tissue"/>
          <String value="myocardium"/>
          <String value="rubber"/>
        </StringListDomain>
        <Documentation>
          Material preset: polyethylene (the paper's virtual material, E 0.2 GPa, nu 0.42),
          soft-tissue (E 10 kPa, nu 0.45), myocardium (E 50 kPa, nu 0.49) or rubber (E 2 MPa,
          nu 0.48). Youngs Modulus, Poissons Ratio and Density override it.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="YoungsModulus" command="SetYoungsModulus" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Young's modulus E, in Pa; 0 = from the material preset.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="PoissonsRatio" command="SetPoissonsRatio" number_of_elements="1"
                            default_values="-1" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="-1" max="0.499"/>
        <Documentation>
          Poisson's ratio nu, dimensionless, in (-1, 0.5); -1 = from the material preset (0 is a
          valid ratio, so it cannot stand for "preset"). Use 0.49 for a nearly incompressible
          tissue.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Density" command="SetDensity" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Density rho, in kg/m^3; 0 = from the material preset.
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Mass" command="SetMass" number_of_elements="1"
                            default_values="consistent" panel_visibility="advanced">
        <StringListDomain name="list">
          <String value="lumped"/>
          <String value="consistent"/>
        </StringListDomain>
        <Documentation>
          Mass matrix of the axial elements: lumped or consistent (the Sclaroff element's mass
          is always consistent).
        </Documentation>
      </StringVectorProperty>

      <StringVectorProperty name="Scale" command="SetScale" number_of_elements="1"
                            default_values="auto">
        <StringListDomain name="list">
          <String value="auto"/>
          <String value="dense"/>
          <String value="reduced"/>
        </StringListDomain>
        <Documentation>
          dense: the method as published, one dense eigensolve over every node; reduced: the
          Sclaroff element on Nodes sampled nodes, every vertex carried by its interpolation, or
          the lowest bar modes by a sparse solver; auto: dense while its time and memory estimate
          fits, reduced beyond.
        </Documentation>
      </StringVectorProperty>

      <IntVectorProperty name="Nodes" command="SetNodes" number_of_elements="1"
                         default_values="0">
        <IntRangeDomain name="range" min="0" max="3000"/>
        <Documentation>
          Model nodes per shape on the reduced Sclaroff path (farthest-point samples); 0 =
          automatic (800 in 3D, 400 in 2D).
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="Dimension" command="SetDimension" number_of_elements="1"
                         default_values="0" panel_visibility="advanced">
        <EnumerationDomain name="enum">
          <Entry value="0" text="Auto"/>
          <Entry value="2" text="2D"/>
          <Entry value="3" text="3D"/>
        </EnumerationDomain>
        <Documentation>
          Auto infers the dimension (an input with constant z is a 2D contour; two contours on one
          oblique plane are morphed in that plane, the outputs in world coordinates); 2D does the
          same, or projects both shapes onto x, y when they share no plane; 3D treats them as
          surfaces.
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="MatchModes" command="SetMatchModes" number_of_elements="1"
                         default_values="0">
        <IntRangeDomain name="range" min="0" max="200"/>
        <Documentation>
          Number of low-order non-rigid modes compared in matching; 0 = automatic (chosen from
          the node counts).
        </Documentation>
      </IntVectorProperty>

      <StringVectorProperty name="Assignment" command="SetAssignment" number_of_elements="1"
                            default_values="global">
        <StringListDomain name="list">
          <String value="global"/>
          <String value="mutual"/>
        </StringListDomain>
        <Documentation>
          global: one-to-one assignment minimising the total affinity (Hungarian); mutual: the
          paper's rule, a pair matches when each node is the other's best candidate.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="MaxAffinity" command="SetMaxAffinity" number_of_elements="1"
                            default_values="4.0">
        <DoubleRangeDomain name="range" min="0.01" max="1000000"/>
        <Documentation>
          Matches whose affinity exceeds this multiple of the median matched affinity are
          rejected, dimensionless.
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Refine" command="SetRefine" number_of_elements="1"
                            default_values="modal-cpd">
        <StringListDomain name="list">
          <String value="modal-cpd"/>
          <String value="none"/>
        </StringListDomain>
        <Documentation>
          modal-cpd: the modal matches refined by an EM registration in which the source moves by
          a similarity plus its own low-order modes, penalised by their elastic energy; every
          vertex gets a point on the target (MatchedPosition) and a confidence. none: the
          paper's modal matching alone.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="MinConfidence" command="SetMinConfidence" number_of_elements="1"
                            default_values="0.0">
        <DoubleRangeDomain name="range" min="0" max="1"/>
        <Documentation>
          Vertices whose match confidence (posterior probability, 0-1) is below this are left
          unmatched (MatchedTarget -1); 0 matches every vertex.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Radius" command="SetRadius" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Neighbourhood radius for the targets of unmatched nodes, in the input's length unit;
          0 = automatic (twice the target's mean node spacing).
        </Documentation>
      </DoubleVectorProperty>

      <OutputPort name="Matched Source" index="0"/>
      <OutputPort name="Match Lines" index="1"/>

      <PropertyGroup label="Model">
        <Property name="Element"/>
        <Property name="Sigma"/>
        <Property name="SigmaFactor"/>
        <Property name="Material"/>
        <Property name="YoungsModulus"/>
        <Property name="PoissonsRatio"/>
        <Property name="Density"/>
        <Property name="Mass"/>
        <Property name="Dimension"/>
        <Property name="Scale"/>
        <Property name="Nodes"/>
      </PropertyGroup>
      <PropertyGroup label="Matching">
        <Property name="MatchModes"/>
        <Property name="Assignment"/>
        <Property name="MaxAffinity"/>
        <Property name="Radius"/>
        <Property name="Refine"/>
        <Property name="MinConfidence"/>
      </PropertyGroup>

      <Hints>
        <ShowInMenu category="ModalMorph"/>
      </Hints>
    </SourceProxy>

    <SourceProxy name="LagrangeMorphFilter" label="Lagrange Morph Filter"
                 class="modalmorph.frontends.filters.LagrangeMorphFilter" si_class="vtkSIPythonSourceProxy">
      <Documentation short_help="Morph a source shape into a target by Lagrange's equation."
                     long_help="Physically based transitional shapes from a source to a target.">
        Matches the two shapes by their FEM modes, then pulls every source node towards its
        match (unmatched nodes towards a neighbourhood estimate) and integrates Lagrange's
        equation of motion by mode superposition. The output is temporal: one time step per
        integration step (model time units, see Time Step), so the animation toolbar plays the
        morph; between steps the shape is interpolated linearly, outside the range it is
        clamped. Point data (input length unit): Displacement (vector from the source),
        DistanceToTarget (to the nearest target point) and DistanceToGoal (to the point the node
        is pulled to). Field data: TimeValue and the frame's metrics MeanDistance, Hausdorff (over the target's bounding-box diagonal),
        StrainEnergy, Matched and Converged. The solve is cached: moving the time slider does
        not re-solve; changing an input or a property does. Bad input is reported in the output
        window and leaves the output empty.
      </Documentation>

      <InputProperty name="Source" port_index="0" command="SetInputConnection">
        <ProxyGroupDomain name="groups">
          <Group name="sources"/>
          <Group name="filters"/>
        </ProxyGroupDomain>
        <DataTypeDomain name="input_type">
          <DataType value="vtkPolyData"/>
        </DataTypeDomain>
        <Documentation>
          The shape the morph starts from: a 2D contour (polylines, constant z) or a 3D
          triangulated surface. The output keeps its cells.
        </Documentation>
      </InputProperty>

      <InputProperty name="Target" port_index="1" command="SetInputConnection">
        <ProxyGroupDomain name="groups">
          <Group name="sources"/>
          <Group name="filters"/>
        </ProxyGroupDomain>
        <DataTypeDomain name="input_type">
          <DataType value="vtkPolyData"/>
        </DataTypeDomain>
        <Documentation>
          The shape the morph ends near: same dimension and length unit as the source; the node
          count may differ.
        </Documentation>
      </InputProperty>

      <StringVectorProperty name="Element" command="SetElement" number_of_elements="1"
                            default_values="sclaroff">
        <StringListDomain name="list">
          <String value="sclaroff"/>
          <String value="axial"/>
        </StringListDomain>
        <Documentation>
          Finite element: sclaroff (Sclaroff's isoparametric Gaussian element, one element over
          the whole shape) or axial (grouped linear bar elements along the edges).
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="Sigma" command="SetSigma" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Gaussian width of the Sclaroff element, in the input's length unit; 0 = automatic
          (Sigma Factor times the mean nearest-neighbour spacing).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="SigmaFactor" command="SetSigmaFactor" number_of_elements="1"
                            default_values="3.0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0.01" max="20"/>
        <Documentation>
          Automatic sigma over the mean nearest-neighbour spacing, dimensionless, in (0, 20].
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Material" command="SetMaterial" number_of_elements="1"
                            default_values="polyethylene">
        <StringListDomain name="list">
          <String value="polyethylene"/>
          <String value="soft-tissue"/>
          <String value="myocardium"/>
          <String value="rubber"/>
        </StringListDomain>
        <Documentation>
          Material preset: polyethylene (the paper's virtual material, E 0.2 GPa, nu 0.42),
          soft-tissue (E 10 kPa, nu 0.45), myocardium (E 50 kPa, nu 0.49) or rubber (E 2 MPa,
          nu 0.48). Youngs Modulus, Poissons Ratio and Density override it.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="YoungsModulus" command="SetYoungsModulus" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Young's modulus E, in Pa; 0 = from the material preset.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="PoissonsRatio" command="SetPoissonsRatio" number_of_elements="1"
                            default_values="-1" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="-1" max="0.499"/>
        <Documentation>
          Poisson's ratio nu, dimensionless, in (-1, 0.5); -1 = from the material preset (0 is a
          valid ratio, so it cannot stand for "preset"). Use 0.49 for a nearly incompressible
          tissue.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Density" command="SetDensity" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Density rho, in kg/m^3; 0 = from the material preset.
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Mass" command="SetMass" number_of_elements="1"
                            default_values="consistent" panel_visibility="advanced">
        <StringListDomain name="list">
          <String value="lumped"/>
          <String value="consistent"/>
        </StringListDomain>
        <Documentation>
          Mass matrix of the axial elements: lumped or consistent (the Sclaroff element's mass
          is always consistent).
        </Documentation>
      </StringVectorProperty>

      <StringVectorProperty name="Scale" command="SetScale" number_of_elements="1"
                            default_values="auto">
        <StringListDomain name="list">
          <String value="auto"/>
          <String value="dense"/>
          <String value="reduced"/>
        </StringListDomain>
        <Documentation>
          dense: the method as published, one dense eigensolve over every node; reduced: the
          Sclaroff element on Nodes sampled nodes, every vertex carried by its interpolation, or
          the lowest bar modes by a sparse solver; auto: dense while its time and memory estimate
          fits, reduced beyond.
        </Documentation>
      </StringVectorProperty>

      <IntVectorProperty name="Nodes" command="SetNodes" number_of_elements="1"
                         default_values="0">
        <IntRangeDomain name="range" min="0" max="3000"/>
        <Documentation>
          Model nodes per shape on the reduced Sclaroff path (farthest-point samples); 0 =
          automatic (800 in 3D, 400 in 2D).
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="Dimension" command="SetDimension" number_of_elements="1"
                         default_values="0" panel_visibility="advanced">
        <EnumerationDomain name="enum">
          <Entry value="0" text="Auto"/>
          <Entry value="2" text="2D"/>
          <Entry value="3" text="3D"/>
        </EnumerationDomain>
        <Documentation>
          Auto infers the dimension (an input with constant z is a 2D contour; two contours on one
          oblique plane are morphed in that plane, the outputs in world coordinates); 2D does the
          same, or projects both shapes onto x, y when they share no plane; 3D treats them as
          surfaces.
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="MatchModes" command="SetMatchModes" number_of_elements="1"
                         default_values="0">
        <IntRangeDomain name="range" min="0" max="200"/>
        <Documentation>
          Number of low-order non-rigid modes compared in matching; 0 = automatic (chosen from
          the node counts).
        </Documentation>
      </IntVectorProperty>

      <StringVectorProperty name="Assignment" command="SetAssignment" number_of_elements="1"
                            default_values="global">
        <StringListDomain name="list">
          <String value="global"/>
          <String value="mutual"/>
        </StringListDomain>
        <Documentation>
          global: one-to-one assignment minimising the total affinity (Hungarian); mutual: the
          paper's rule, a pair matches when each node is the other's best candidate.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="MaxAffinity" command="SetMaxAffinity" number_of_elements="1"
                            default_values="4.0">
        <DoubleRangeDomain name="range" min="0.01" max="1000000"/>
        <Documentation>
          Matches whose affinity exceeds this multiple of the median matched affinity are
          rejected, dimensionless.
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Refine" command="SetRefine" number_of_elements="1"
                            default_values="modal-cpd">
        <StringListDomain name="list">
          <String value="modal-cpd"/>
          <String value="none"/>
        </StringListDomain>
        <Documentation>
          modal-cpd: the modal matches refined by an EM registration in which the source moves by
          a similarity plus its own low-order modes, penalised by their elastic energy; every
          vertex gets a point on the target (MatchedPosition) and a confidence. none: the
          paper's modal matching alone.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="MinConfidence" command="SetMinConfidence" number_of_elements="1"
                            default_values="0.0">
        <DoubleRangeDomain name="range" min="0" max="1"/>
        <Documentation>
          Vertices whose match confidence (posterior probability, 0-1) is below this are left
          unmatched (MatchedTarget -1); 0 matches every vertex.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Radius" command="SetRadius" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Neighbourhood radius for the targets of unmatched nodes, in the input's length unit;
          0 = automatic (twice the target's mean node spacing).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="ModesFraction" command="SetModesFraction" number_of_elements="1"
                            default_values="0.75">
        <DoubleRangeDomain name="range" min="0.01" max="1"/>
        <Documentation>
          Fraction of the model's modes kept in mode superposition, in (0, 1]; fewer modes give
          a smoother morph that ends farther from the target.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Damping" command="SetDamping" number_of_elements="2"
                            default_values="0.7 1.0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0 0" max="10 10"/>
        <Documentation>
          Critical-damping ratios at the low and the high end of the retained modes
          (dimensionless, 1 is critical damping), in [0, 10].
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="LoadStiffness" command="SetLoadStiffness" number_of_elements="1"
                            default_values="2.0">
        <DoubleRangeDomain name="range" min="0.001" max="1000000"/>
        <Documentation>
          Stiffness k of the springs pulling the nodes to their targets, in units of the
          fundamental elastic eigenvalue (dimensionless).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="InitialDisplacement" command="SetInitialDisplacement"
                            number_of_elements="1" default_values="0.0"
                            panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="-100" max="100"/>
        <Documentation>
          Initial modal displacement cx, as a fraction of the expected one (paper eq. 3); 0
          starts at the source shape.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="InitialVelocity" command="SetInitialVelocity"
                            number_of_elements="1" default_values="0.0"
                            panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="-100" max="100"/>
        <Documentation>
          Initial modal velocity cv, as a multiple of the initial displacement per time unit
          (paper eq. 4).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="TimeStep" command="SetTimeStep" number_of_elements="1"
                            default_values="1.0">
        <DoubleRangeDomain name="range" min="0.001" max="10000"/>
        <Documentation>
          Time step dt of the stop test, in units of 1/omega_1 (omega_1: the fundamental elastic
          angular frequency): the settling time is found on the grid 0, dt, 2 dt, ...; the
          output's time steps are set by Frames.
        </Documentation>
      </DoubleVectorProperty>

      <IntVectorProperty name="Steps" command="SetSteps" number_of_elements="1"
                         default_values="200">
        <IntRangeDomain name="range" min="1" max="100000"/>
        <Documentation>
          Largest number of time steps of the stop test: the morph spans at most Steps x
          TimeStep (less when it settles first, see Tolerance).
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="Frames" command="SetFrames" number_of_elements="1"
                         default_values="30">
        <IntRangeDomain name="range" min="2" max="10000"/>
        <Documentation>
          Number of output time steps, evenly spaced from the source (time 0) to the settled
          shape; each is the exact solution at its time, whatever TimeStep is.
        </Documentation>
      </IntVectorProperty>

      <DoubleVectorProperty name="Tolerance" command="SetTolerance" number_of_elements="1"
                            default_values="0.001">
        <DoubleRangeDomain name="range" min="0" max="0.999"/>
        <Documentation>
          The morph has settled once every vertex is proven to stay within Tolerance times the
          target's size of the final shape (position and velocity of every mode; the size is
          2 sqrt(dim) times the target's RMS distance from its centroid, which does not change
          as the shape turns); 0 runs all the steps.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="TimestepValues" repeatable="1" information_only="1">
        <TimeStepsInformationHelper/>
        <Documentation>
          The morph's frame times (read only), Frames of them.
        </Documentation>
      </DoubleVectorProperty>

      <PropertyGroup label="Model">
        <Property name="Element"/>
        <Property name="Sigma"/>
        <Property name="SigmaFactor"/>
        <Property name="Material"/>
        <Property name="YoungsModulus"/>
        <Property name="PoissonsRatio"/>
        <Property name="Density"/>
        <Property name="Mass"/>
        <Property name="Dimension"/>
        <Property name="Scale"/>
        <Property name="Nodes"/>
      </PropertyGroup>
      <PropertyGroup label="Matching">
        <Property name="MatchModes"/>
        <Property name="Assignment"/>
        <Property name="MaxAffinity"/>
        <Property name="Radius"/>
        <Property name="Refine"/>
        <Property name="MinConfidence"/>
      </PropertyGroup>
      <PropertyGroup label="Dynamics">
        <Property name="ModesFraction"/>
        <Property name="Damping"/>
        <Property name="LoadStiffness"/>
        <Property name="InitialDisplacement"/>
        <Property name="InitialVelocity"/>
        <Property name="TimeStep"/>
        <Property name="Steps"/>
        <Property name="Frames"/>
        <Property name="Tolerance"/>
      </PropertyGroup>

      <Hints>
        <ShowInMenu category="ModalMorph"/>
      </Hints>
    </SourceProxy>

    <SourceProxy name="ModalSequenceFilter" label="Modal Sequence Filter"
                 class="modalmorph.frontends.filters.ModalSequenceFilter" si_class="vtkSIPythonSourceProxy">
      <Documentation short_help="Morph through the time steps of a temporal input (keyframes)."
                     long_help="One morph through keyframe shapes, e.g. the phases of a cardiac cycle.">
        The input is a temporal polydata source with one shape per time step (a .pvd collection
        or a file series of segmented surfaces or contours, one per phase). Keyframe i is the
        input's i-th time step; segment i morphs the first keyframe's mesh, where segment i - 1
        left it, to keyframe i + 1 with the same engine as the Lagrange Morph Filter, so every
        vertex is tracked through the whole cycle. The output is temporal: keyframe i at time i,
        each segment's frames in between. Periodic adds the return to the first keyframe. Point
        and field data as the Lagrange Morph Filter's (measured against the keyframe each frame
        moves to), plus field data Segment and Keyframe (-1 between keyframes). The solve is
        cached: moving the time slider does not re-solve.
      </Documentation>

      <InputProperty name="Input" port_index="0" command="SetInputConnection">
        <ProxyGroupDomain name="groups">
          <Group name="sources"/>
          <Group name="filters"/>
        </ProxyGroupDomain>
        <DataTypeDomain name="input_type">
          <DataType value="vtkPolyData"/>
        </DataTypeDomain>
        <Documentation>
          A temporal source of 2D contours or 3D surfaces, one shape per time step (at least
          2), in one length unit; the output keeps the first step's cells.
        </Documentation>
      </InputProperty>

      <IntVectorProperty name="Periodic" command="SetPeriodic" number_of_elements="1"
                         default_values="0">
        <BooleanDomain name="bool"/>
        <Documentation>
          Return from the last keyframe to the first (a closed cycle, e.g. ED to ES to ED).
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="FramesPerSegment" command="SetFramesPerSegment"
                         number_of_elements="1" default_values="0">
        <IntRangeDomain name="range" min="0" max="10000"/>
        <Documentation>
          Frames each segment adds after its start, so keyframe i is frame i times this; 0 uses
          Frames less one.
        </Documentation>
      </IntVectorProperty>

      <StringVectorProperty name="Element" command="SetElement" number_of_elements="1"
                            default_values="sclaroff">
        <StringListDomain name="list">
          <String value="sclaroff"/>
          <String value="axial"/>
        </StringListDomain>
        <Documentation>
          Finite element: sclaroff (Sclaroff's isoparametric Gaussian element, one element over
          the whole shape) or axial (grouped linear bar elements along the edges).
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="Sigma" command="SetSigma" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Gaussian width of the Sclaroff element, in the input's length unit; 0 = automatic
          (Sigma Factor times the mean nearest-neighbour spacing).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="SigmaFactor" command="SetSigmaFactor" number_of_elements="1"
                            default_values="3.0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0.01" max="20"/>
        <Documentation>
          Automatic sigma over the mean nearest-neighbour spacing, dimensionless, in (0, 20].
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Material" command="SetMaterial" number_of_elements="1"
                            default_values="polyethylene">
        <StringListDomain name="list">
          <String value="polyethylene"/>
          <String value="soft-tissue"/>
          <String value="myocardium"/>
          <String value="rubber"/>
        </StringListDomain>
        <Documentation>
          Material preset: polyethylene (the paper's virtual material, E 0.2 GPa, nu 0.42),
          soft-tissue (E 10 kPa, nu 0.45), myocardium (E 50 kPa, nu 0.49) or rubber (E 2 MPa,
          nu 0.48). Youngs Modulus, Poissons Ratio and Density override it.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="YoungsModulus" command="SetYoungsModulus" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Young's modulus E, in Pa; 0 = from the material preset.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="PoissonsRatio" command="SetPoissonsRatio" number_of_elements="1"
                            default_values="-1" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="-1" max="0.499"/>
        <Documentation>
          Poisson's ratio nu, dimensionless, in (-1, 0.5); -1 = from the material preset (0 is a
          valid ratio, so it cannot stand for "preset"). Use 0.49 for a nearly incompressible
          tissue.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Density" command="SetDensity" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Density rho, in kg/m^3; 0 = from the material preset.
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Mass" command="SetMass" number_of_elements="1"
                            default_values="consistent" panel_visibility="advanced">
        <StringListDomain name="list">
          <String value="lumped"/>
          <String value="consistent"/>
        </StringListDomain>
        <Documentation>
          Mass matrix of the axial elements: lumped or consistent (the Sclaroff element's mass
          is always consistent).
        </Documentation>
      </StringVectorProperty>

      <StringVectorProperty name="Scale" command="SetScale" number_of_elements="1"
                            default_values="auto">
        <StringListDomain name="list">
          <String value="auto"/>
          <String value="dense"/>
          <String value="reduced"/>
        </StringListDomain>
        <Documentation>
          dense: the method as published, one dense eigensolve over every node; reduced: the
          Sclaroff element on Nodes sampled nodes, every vertex carried by its interpolation, or
          the lowest bar modes by a sparse solver; auto: dense while its time and memory estimate
          fits, reduced beyond.
        </Documentation>
      </StringVectorProperty>

      <IntVectorProperty name="Nodes" command="SetNodes" number_of_elements="1"
                         default_values="0">
        <IntRangeDomain name="range" min="0" max="3000"/>
        <Documentation>
          Model nodes per shape on the reduced Sclaroff path (farthest-point samples); 0 =
          automatic (800 in 3D, 400 in 2D).
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="Dimension" command="SetDimension" number_of_elements="1"
                         default_values="0" panel_visibility="advanced">
        <EnumerationDomain name="enum">
          <Entry value="0" text="Auto"/>
          <Entry value="2" text="2D"/>
          <Entry value="3" text="3D"/>
        </EnumerationDomain>
        <Documentation>
          Auto infers the dimension (an input with constant z is a 2D contour; two contours on one
          oblique plane are morphed in that plane, the outputs in world coordinates); 2D does the
          same, or projects both shapes onto x, y when they share no plane; 3D treats them as
          surfaces.
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="MatchModes" command="SetMatchModes" number_of_elements="1"
                         default_values="0">
        <IntRangeDomain name="range" min="0" max="200"/>
        <Documentation>
          Number of low-order non-rigid modes compared in matching; 0 = automatic (chosen from
          the node counts).
        </Documentation>
      </IntVectorProperty>

      <StringVectorProperty name="Assignment" command="SetAssignment" number_of_elements="1"
                            default_values="global">
        <StringListDomain name="list">
          <String value="global"/>
          <String value="mutual"/>
        </StringListDomain>
        <Documentation>
          global: one-to-one assignment minimising the total affinity (Hungarian); mutual: the
          paper's rule, a pair matches when each node is the other's best candidate.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="MaxAffinity" command="SetMaxAffinity" number_of_elements="1"
                            default_values="4.0">
        <DoubleRangeDomain name="range" min="0.01" max="1000000"/>
        <Documentation>
          Matches whose affinity exceeds this multiple of the median matched affinity are
          rejected, dimensionless.
        </Documentation>
      </DoubleVectorProperty>

      <StringVectorProperty name="Refine" command="SetRefine" number_of_elements="1"
                            default_values="modal-cpd">
        <StringListDomain name="list">
          <String value="modal-cpd"/>
          <String value="none"/>
        </StringListDomain>
        <Documentation>
          modal-cpd: the modal matches refined by an EM registration in which the source moves by
          a similarity plus its own low-order modes, penalised by their elastic energy; every
          vertex gets a point on the target (MatchedPosition) and a confidence. none: the
          paper's modal matching alone.
        </Documentation>
      </StringVectorProperty>

      <DoubleVectorProperty name="MinConfidence" command="SetMinConfidence" number_of_elements="1"
                            default_values="0.0">
        <DoubleRangeDomain name="range" min="0" max="1"/>
        <Documentation>
          Vertices whose match confidence (posterior probability, 0-1) is below this are left
          unmatched (MatchedTarget -1); 0 matches every vertex.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Radius" command="SetRadius" number_of_elements="1"
                            default_values="0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0"/>
        <Documentation>
          Neighbourhood radius for the targets of unmatched nodes, in the input's length unit;
          0 = automatic (twice the target's mean node spacing).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="ModesFraction" command="SetModesFraction" number_of_elements="1"
                            default_values="0.75">
        <DoubleRangeDomain name="range" min="0.01" max="1"/>
        <Documentation>
          Fraction of the model's modes kept in mode superposition, in (0, 1]; fewer modes give
          a smoother morph that ends farther from the target.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="Damping" command="SetDamping" number_of_elements="2"
                            default_values="0.7 1.0" panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="0 0" max="10 10"/>
        <Documentation>
          Critical-damping ratios at the low and the high end of the retained modes
          (dimensionless, 1 is critical damping), in [0, 10].
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="LoadStiffness" command="SetLoadStiffness" number_of_elements="1"
                            default_values="2.0">
        <DoubleRangeDomain name="range" min="0.001" max="1000000"/>
        <Documentation>
          Stiffness k of the springs pulling the nodes to their targets, in units of the
          fundamental elastic eigenvalue (dimensionless).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="InitialDisplacement" command="SetInitialDisplacement"
                            number_of_elements="1" default_values="0.0"
                            panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="-100" max="100"/>
        <Documentation>
          Initial modal displacement cx, as a fraction of the expected one (paper eq. 3); 0
          starts at the source shape.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="InitialVelocity" command="SetInitialVelocity"
                            number_of_elements="1" default_values="0.0"
                            panel_visibility="advanced">
        <DoubleRangeDomain name="range" min="-100" max="100"/>
        <Documentation>
          Initial modal velocity cv, as a multiple of the initial displacement per time unit
          (paper eq. 4).
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="TimeStep" command="SetTimeStep" number_of_elements="1"
                            default_values="1.0">
        <DoubleRangeDomain name="range" min="0.001" max="10000"/>
        <Documentation>
          Time step dt of the stop test, in units of 1/omega_1 (omega_1: the fundamental elastic
          angular frequency): the settling time is found on the grid 0, dt, 2 dt, ...; the
          output's time steps are set by Frames.
        </Documentation>
      </DoubleVectorProperty>

      <IntVectorProperty name="Steps" command="SetSteps" number_of_elements="1"
                         default_values="200">
        <IntRangeDomain name="range" min="1" max="100000"/>
        <Documentation>
          Largest number of time steps of the stop test: the morph spans at most Steps x
          TimeStep (less when it settles first, see Tolerance).
        </Documentation>
      </IntVectorProperty>

      <IntVectorProperty name="Frames" command="SetFrames" number_of_elements="1"
                         default_values="30">
        <IntRangeDomain name="range" min="2" max="10000"/>
        <Documentation>
          Number of output time steps, evenly spaced from the source (time 0) to the settled
          shape; each is the exact solution at its time, whatever TimeStep is.
        </Documentation>
      </IntVectorProperty>

      <DoubleVectorProperty name="Tolerance" command="SetTolerance" number_of_elements="1"
                            default_values="0.001">
        <DoubleRangeDomain name="range" min="0" max="0.999"/>
        <Documentation>
          The morph has settled once every vertex is proven to stay within Tolerance times the
          target's size of the final shape (position and velocity of every mode; the size is
          2 sqrt(dim) times the target's RMS distance from its centroid, which does not change
          as the shape turns); 0 runs all the steps.
        </Documentation>
      </DoubleVectorProperty>

      <DoubleVectorProperty name="TimestepValues" repeatable="1" information_only="1">
        <TimeStepsInformationHelper/>
        <Documentation>
          The sequence's frame times (read only); keyframe i is at time i.
        </Documentation>
      </DoubleVectorProperty>

      <PropertyGroup label="Model">
        <Property name="Element"/>
        <Property name="Sigma"/>
        <Property name="SigmaFactor"/>
        <Property name="Material"/>
        <Property name="YoungsModulus"/>
        <Property name="PoissonsRatio"/>
        <Property name="Density"/>
        <Property name="Mass"/>
        <Property name="Dimension"/>
        <Property name="Scale"/>
        <Property name="Nodes"/>
      </PropertyGroup>
      <PropertyGroup label="Matching">
        <Property name="MatchModes"/>
        <Property name="Assignment"/>
        <Property name="MaxAffinity"/>
        <Property name="Radius"/>
        <Property name="Refine"/>
        <Property name="MinConfidence"/>
      </PropertyGroup>
      <PropertyGroup label="Dynamics">
        <Property name="ModesFraction"/>
        <Property name="Damping"/>
        <Property name="LoadStiffness"/>
        <Property name="InitialDisplacement"/>
        <Property name="InitialVelocity"/>
        <Property name="TimeStep"/>
        <Property name="Steps"/>
        <Property name="Frames"/>
        <Property name="Tolerance"/>
      </PropertyGroup>

      <Hints>
        <ShowInMenu category="ModalMorph"/>
      </Hints>
    </SourceProxy>

  </ProxyGroup>
</ServerManagerConfiguration>
